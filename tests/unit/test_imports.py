"""The import rule (docs/architecture.md): imports point one way, from the scene up to the
command line. Every module of python/sphere_triax is parsed with ``ast``; each import of the
package, at the top of a module or inside a function, is checked against :data:`LAYERS`: a
module imports its own layer and those below it, never one above. ``analysis/`` reads run
folders (and a sweep's ledger) and imports nothing that imports the FEM stack
(:data:`FEM_STACK`), directly or through the package's modules. :data:`KEPT_APART` names
modules that do not import each other although the order would allow it, and
:data:`EXCEPTIONS` the wrong-direction imports still allowed."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

from conftest import REPO

PACKAGE = REPO / "python" / "sphere_triax"

#: The layers, lowest first, and their modules (a subpackage by its name: every module in
#: it). Every module of the package must be listed: a new one is added where it belongs.
LAYERS = {
    "config": (
        "__init__",
        "files",
        "compat",
        "interrupt",
        "progress",
        "scene",
        "size_field",
        "estimate",
    ),
    "core": (
        "material",
        "mesh",
        "contact",
        "history",
        "measurements",
        "plastic_zones",
        "newton",
        "records",
        "solver",
        "step_policies",
        "stepping",
    ),
    "run": ("curves", "run_folder", "checkpoint", "output", "simulation"),
    "engine": ("batch", "sweep", "study", "runs"),
    "analysis": ("analysis",),
    "cli": ("cli", "commands", "after_run"),
}
ORDER = tuple(LAYERS)
LAYER_OF = {module: layer for layer, modules in LAYERS.items() for module in modules}

#: The layers analysis/ may import from the package (below it; the FEM stack never).
ANALYSIS_MAY_IMPORT = ("config", "run", "engine", "analysis")
#: What analysis/ must not import, directly or through the package's modules.
FEM_STACK = ("dolfinx", "ufl", "petsc4py", "basix", "ffcx", "gmsh")

#: Modules kept apart inside the order: the checkpoint stores the stepping's state
#: (records.py) without the stepping, the writer writes what it is given without the
#: problem or the stepping.
KEPT_APART = {"checkpoint": ("stepping",), "output": ("solver", "stepping")}

#: Wrong-direction imports still allowed (none): the test prints them; a pair that is no
#: longer found fails test_every_exception_is_still_there, so the set only shrinks.
EXCEPTIONS: set[tuple[str, str]] = set()


def module_names(root: Path = PACKAGE) -> dict[str, Path]:
    """Dotted names inside the package (``cli``, ``analysis.stages``; the package's own
    ``__init__.py`` is ``__init__``, a subpackage's is the subpackage) and their files."""
    out = {}
    for path in sorted(root.rglob("*.py")):
        parts = list(path.relative_to(root).with_suffix("").parts)
        if parts[-1] == "__init__" and len(parts) > 1:
            parts.pop()
        out[".".join(parts)] = path
    return out


def layer_of(name: str) -> str | None:
    """The layer of a dotted module name of the package (None: not in :data:`LAYERS`)."""
    return LAYER_OF.get(name) or LAYER_OF.get(name.split(".")[0])


def imports_of(name: str, source: str, known) -> tuple[list[tuple[str, int]], set[str]]:
    """(the package modules ``name`` imports, with their line numbers; the top-level names
    of the other modules it imports), from anywhere in its source. ``known``: the package's
    dotted module names (``from sphere_triax import X`` imports module X if there is one)."""
    package = name.split(".")[:-1] if name != "__init__" else []
    if name in known and known[name].name == "__init__.py" and name != "__init__":
        package = name.split(".")  # a subpackage's __init__: relative to itself
    ours, others = [], set()

    def add(dotted: str, line: int) -> None:
        if dotted == "sphere_triax" or dotted.startswith("sphere_triax."):
            inner = dotted.removeprefix("sphere_triax").lstrip(".")
            ours.append((inner or "__init__", line))
        else:
            others.add(dotted.split(".")[0])

    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            for alias in node.names:
                add(alias.name, node.lineno)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package[: len(package) - (node.level - 1)]
                dotted = ".".join(["sphere_triax", *base, *filter(None, [node.module])])
            else:
                dotted = node.module or ""
            for alias in node.names:
                inner = dotted.removeprefix("sphere_triax").lstrip(".")
                sub = f"{inner}.{alias.name}" if inner else alias.name
                is_module = dotted.startswith("sphere_triax") and sub in known
                add(f"sphere_triax.{sub}" if is_module else dotted, node.lineno)
    return ours, others


def check(sources: dict[str, str]) -> tuple[list[str], set[tuple[str, str]]]:
    """(the violations of the rule, as lines; the :data:`EXCEPTIONS` pairs found) for the
    modules ``sources`` (dotted name -> source text)."""
    known = {n: Path(f"{n.replace('.', '/')}.py") for n in sources}
    known.update({n: p for n, p in module_names().items() if n in sources})
    parsed = {n: imports_of(n, text, known) for n, text in sources.items()}
    problems, excused = [], set()
    for name, (ours, _) in parsed.items():
        mine = layer_of(name)
        if mine is None:
            problems.append(f"{name}: not in LAYERS (add it to its layer)")
            continue
        for target, line in ours:
            theirs = layer_of(target)
            if theirs is None:
                problems.append(f"{name}:{line}: imports {target}, which is not in LAYERS")
                continue
            wrong = ORDER.index(theirs) > ORDER.index(mine)
            wrong = wrong or target in KEPT_APART.get(name, ())
            if mine == "analysis" and theirs not in ANALYSIS_MAY_IMPORT:
                wrong = True
            if not wrong:
                continue
            if (name, target) in EXCEPTIONS:
                excused.add((name, target))
                continue
            problems.append(f"{name}:{line}: {mine} imports {target} ({theirs})")
    for name in parsed:
        if layer_of(name) != "analysis":
            continue
        seen, todo = {name: [name]}, [name]
        while todo:
            current = todo.pop()
            for target, _ in parsed.get(current, ((), ()))[0]:
                if target not in seen and target in parsed:
                    seen[target] = [*seen[current], target]
                    todo.append(target)
        for reached, chain in seen.items():
            stack = sorted(set(FEM_STACK) & parsed[reached][1])
            if stack:
                path = " -> ".join(chain)
                problems.append(f"{name}: reaches {', '.join(stack)} through {path}")
    return problems, excused


@pytest.fixture(scope="module")
def package_sources() -> dict[str, str]:
    return {n: p.read_text(encoding="utf-8") for n, p in module_names().items()}


def test_imports_point_one_way(package_sources, capsys):
    problems, excused = check(package_sources)
    with capsys.disabled():
        shown = ", ".join(f"{a} -> {b}" for a, b in sorted(excused)) or "none"
        print(f"\ntest_imports: wrong-direction imports excused (EXCEPTIONS): {shown}")
    assert not problems, "\n".join(problems)


def test_every_exception_is_still_there(package_sources):
    _, excused = check(package_sources)
    gone = sorted(EXCEPTIONS - excused)
    assert not gone, f"no longer imported: remove from EXCEPTIONS: {gone}"


def test_the_check_sees_wrong_imports_at_any_depth():
    """A config module importing the core at the top, the core importing the command line
    inside a function, the checkpoint importing the stepping, analysis/ importing the core,
    the FEM stack directly, or through a run-layer module that imports it: each is one
    violation."""
    sources = {
        "scene": "from sphere_triax.solver import ParticleProblem\n",
        "mesh": "def f():\n    from sphere_triax import cli\n",
        "solver": "",
        "cli": "",
        "checkpoint": "from sphere_triax.stepping import StepRecord\n",
        "stepping": "",
        "output": "import dolfinx\n",
        "files": "",
        "analysis.a": "from sphere_triax import mesh\n",
        "analysis.b": "import ufl\n",
        "analysis.c": "from sphere_triax.output import SCHEMA\nfrom . import d\n",
        "analysis.d": "from sphere_triax import files\n",
    }
    problems, _ = check(sources)
    assert any(p.startswith("scene:1: config imports solver") for p in problems), problems
    assert any(p.startswith("mesh:2: core imports cli") for p in problems), problems
    assert any(p.startswith("checkpoint:1: run imports stepping") for p in problems), problems
    assert any(p.startswith("analysis.a:1: analysis imports mesh") for p in problems), problems
    assert any(p.startswith("analysis.b: reaches ufl") for p in problems), problems
    assert any("analysis.c -> output" in p for p in problems), problems
    assert len(problems) == 6, problems
