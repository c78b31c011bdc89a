"""Does a higher-order predictor save Newton iterations? (issue 8, item 2; newton.md)

The solver starts each sub-step's Newton iteration from the linear extrapolation of the last
two converged displacements (``ParticleProblem.predict``). Here, for the run only, the start
is the quadratic Lagrange extrapolation through the last three converged displacements
(uneven sub-steps allowed; linear where fewer than three are known since the last reversal),
and the Newton iterations and forces are compared with the code's own predictor:

    .venv/bin/python benchmarks/predictor_order.py SCENE.toml [SCENE.toml ...]

Scenes used in newton.md: benchmarks/scenes/newton_1-1-1_h0.15_coarse.toml (the tests'),
benchmarks/scenes/newton_1-1-1_h0.12.toml and its elastic twin, one process.
"""

import sys
import time

from mpi4py import MPI

import sphere_triax.compat  # noqa: F401  (before any DOLFINx/PETSc import)
from sphere_triax.scene import load_scene
from sphere_triax.simulation import simulate
from sphere_triax.solver import ParticleProblem

OWN = ParticleProblem.predict


def quadratic():
    """A predictor that remembers the converged displacements it is shown (by time)."""
    known = {}

    def predict(self, current, previous, t):
        if previous is None or current.time <= previous.time:
            known.clear()  # the start, or the walls reverse: nothing to extrapolate
            return OWN(self, current, previous, t)
        known[previous.time] = previous.arrays["displacement"].copy()
        known[current.time] = current.arrays["displacement"].copy()
        times = sorted(s for s in known if s <= current.time)[-3:]
        for s in set(known) - set(times):
            del known[s]  # later times: a cut-back's discarded sub-steps
        if len(times) < 3 or times[1] != previous.time:
            return OWN(self, current, previous, t)
        (t0, t1, t2), (u0, u1, u2) = times, [known[s] for s in times]
        w0 = (t - t1) * (t - t2) / ((t0 - t1) * (t0 - t2))
        w1 = (t - t0) * (t - t2) / ((t1 - t0) * (t1 - t2))
        w2 = (t - t0) * (t - t1) / ((t2 - t0) * (t2 - t1))
        self.u.x.array[:] = w0 * u0 + w1 * u1 + w2 * u2

    return predict


def main(paths):
    print("| scene | predictor | Newton its | per reported step | cut-backs | wall s | "
          "forces at the last step (N) |")  # fmt: skip
    print("|---|---|---|---|---|---|---|")
    for path in paths:
        scene = load_scene(path)
        for name, predict in (("linear (the code's)", OWN), ("quadratic", quadratic())):
            ParticleProblem.predict = predict
            t0 = time.perf_counter()
            outcome, _ = simulate(scene, None, MPI.COMM_WORLD)
            wall = time.perf_counter() - t0
            its = [r.newton_iterations for r in outcome.records[1:]]
            cuts = sum(r.cutbacks for r in outcome.records)
            F = " / ".join(f"{f:.4f}" for f in outcome.records[-1].force)
            done = "" if outcome.completed else " (not completed)"
            print(f"| {path} | {name} | {sum(its)}{done} | {' '.join(map(str, its))} | "
                  f"{cuts} | {wall:.1f} | {F} |", flush=True)  # fmt: skip
        ParticleProblem.predict = OWN


if __name__ == "__main__":
    main(sys.argv[1:])
