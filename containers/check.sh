#!/bin/sh
# The container check (`make container-check`): builds the Debian trixie image with a real
# Docker engine and checks it against the venv.
#
#   1. makes the base image debian:trixie-slim when it is missing (debootstrap, no registry);
#   2. builds containers/Dockerfile (Debian packages only, --network host for apt);
#   3. runs demos/scenes/default.toml in the container (as the calling user, form cache on a
#      volume) and with the venv, and compares the wall forces;
#   4. runs the test suite inside the container (pytest; lint is not the image's job).
#
# Exits non-zero when any step fails. Environment: DOCKER (client, default docker), IMAGE
# (default sphere-triax), CACHE_VOLUME (form cache, default sphere-triax-cache), VENV
# (default .venv, made by `make setup`), PYTEST_ARGS (extra words for the in-image pytest,
# e.g. a test file or -x; no quoting).
set -eu
cd "$(dirname "$0")/.."

DOCKER=${DOCKER:-docker}
IMAGE=${IMAGE:-sphere-triax}
BASE=debian:trixie-slim
CACHE_VOLUME=${CACHE_VOLUME:-sphere-triax-cache}
VENV=${VENV:-.venv}
SCENE=demos/scenes/default.toml
# Relative force tolerance (of the largest |F|), container (DOLFINx 0.9, Debian gmsh 4.13.1)
# against the venv (DOLFINx 0.11, gmsh 4.15.2). The two gmsh versions mesh the default scene
# identically today (nodes equal to 4e-16 mm; forces agree to 3e-13), but on other sizes they
# move nodes by up to 2.5e-3 mm, which moved the forces by 4.5e-6 at most (size 0.06 mm,
# DOLFINx 0.11 with either gmsh). 1e-5 = about twice that largest gmsh effect: a changed gmsh
# mesh passes, a model or assembly difference of 1e-4 and more does not.
FORCE_RTOL=1e-5

fail() { echo "container-check: $*" >&2; exit 1; }
t0=$(date +%s)
step() { echo "== container-check [$(($(date +%s) - t0)) s]: $*"; }

"$DOCKER" info >/dev/null 2>&1 || fail "no Docker engine answers '$DOCKER info' (start dockerd)"
[ -x "$VENV/bin/sphere-triax" ] || fail "no $VENV/bin/sphere-triax: run 'make setup' first"

if ! "$DOCKER" image inspect "$BASE" >/dev/null 2>&1; then
    step "making the base image $BASE with debootstrap (no registry needed)"
    command -v debootstrap >/dev/null 2>&1 || fail "debootstrap is missing (apt-get install debootstrap)"
    [ "$(id -u)" = 0 ] || fail "debootstrap needs root to make $BASE"
    root=$(mktemp -d)
    debootstrap --variant=minbase trixie "$root/rootfs" >"$root/debootstrap.log" 2>&1 ||
        { tail -20 "$root/debootstrap.log" >&2; rm -rf "$root"; fail "debootstrap failed"; }
    tar -C "$root/rootfs" -c . | "$DOCKER" import - "$BASE" >/dev/null
    rm -rf "$root"
fi

# The commit of this checkout, recorded in the image (which has no .git) for run.json and
# the batch manifest; uncommitted changes are built too but not named by it.
sha=$(git rev-parse HEAD 2>/dev/null) || sha=unknown
step "building $IMAGE from containers/Dockerfile in $(pwd) (commit $sha)"
"$DOCKER" build -q --network host --build-arg GIT_SHA="$sha" -f containers/Dockerfile \
    -t "$IMAGE" . >/dev/null

work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT INT TERM
cp "$SCENE" "$work/scene.toml"

step "running $SCENE in the container"
"$DOCKER" run --rm --user "$(id -u):$(id -g)" -v "$work":/data -v "$CACHE_VOLUME":/cache \
    "$IMAGE" run /data/scene.toml --out /data/container -q
step "running $SCENE in $VENV"
"$VENV/bin/sphere-triax" run "$SCENE" --out "$work/venv" -q

step "comparing the forces (relative tolerance $FORCE_RTOL)"
"$VENV/bin/python" - "$work/container/curves.h5" "$work/venv/curves.h5" "$FORCE_RTOL" <<'EOF'
import sys

import h5py
import numpy as np

paths, rtol = sys.argv[1:3], float(sys.argv[3])
runs = []
for path in paths:
    with h5py.File(path) as f:
        if f.attrs["status"] != "completed":
            sys.exit(f"container-check: {path}: status {f.attrs['status']}, not completed")
        forces = np.array([f[c][:] for c in ("F_x", "F_y", "F_z")])
        runs.append((f.attrs["dolfinx_version"], forces))
(va, fa), (vb, fb) = runs
if fa.shape != fb.shape:
    sys.exit(f"container-check: {fa.shape[1]} steps in the container, {fb.shape[1]} in the venv")
diff = np.max(np.abs(fa - fb)) / np.max(np.abs(fb))
for name, version, forces in (("container", va, fa), ("venv", vb, fb)):
    final = np.array2string(forces[:, -1], precision=6)
    print(f"{name:>9}: final F_x F_y F_z = {final} N (DOLFINx {version})")
print(f"max |dF| / max |F| over all steps = {diff:.3g} (tolerance {rtol:g})")
if not diff <= rtol:
    sys.exit("container-check: the container's forces differ from the venv's")
EOF

step "running the test suite in the container"
# tests/integration/test_table1.py reads the paper's values beside the checkout (../shared/paper,
# /shared/paper for the image's /src) and skips without them: mount them there (read-only)
# where they exist, so that nothing is skipped for that.
paper=$(cd .. && pwd)/shared/paper
paper_mount=
[ -f "$paper/values.toml" ] && paper_mount="-v $paper:/shared/paper:ro"
# shellcheck disable=SC2086  # paper_mount and PYTEST_ARGS are lists of words
"$DOCKER" run --rm -v "$CACHE_VOLUME":/cache $paper_mount -w /src --entrypoint python3 \
    "$IMAGE" -m pytest -q -rs -p no:cacheprovider ${PYTEST_ARGS:-}

step "passed"
