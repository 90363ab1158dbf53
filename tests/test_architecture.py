"""The layout's rules (docs/architecture.md) hold: every import of auvmj/ and controllers/ runs down the
table of allowed arrows, no private name crosses a module, and no MuJoCo reaches the linear layer or the
controllers. Read from the source with ast (imports inside functions included), so nothing is run."""

from __future__ import annotations

import ast
from collections import defaultdict
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

BASE = {"errors"}
ALLOWED: dict[str, set[str]] = {
    "errors": set(), "defaults": BASE, "report": BASE, "inputs": BASE, "plant": BASE, "outputs": BASE,
    "controllers": {"errors", "inputs", "plant"},
    "scenario": {"errors", "inputs", "controllers"},
    "linear": {"errors", "plant", "report", "outputs", "controllers"},
    "vehicle": {"errors", "inputs", "plant", "scenario"},
    "runlog": {"errors", "inputs", "outputs", "plant"},
    "sim": {"errors", "outputs", "plant", "controllers", "scenario", "linear", "vehicle", "runlog"},
}
_BELOW_STUDIES = {"errors", "defaults", "report", "inputs", "plant", "outputs", "controllers", "scenario", "linear",
                  "vehicle", "runlog", "sim"}
ALLOWED["campaign"] = set(_BELOW_STUDIES)
ALLOWED["gym"] = {"errors", "inputs", "scenario", "sim"}
ALLOWED["studies"] = _BELOW_STUDIES | {"campaign"}
ALLOWED["commands"] = _BELOW_STUDIES | {"campaign", "gym", "studies"}
ALLOWED["completion"] = {"errors", "controllers"}
ALLOWED["cli"] = {"commands", "completion", "errors", "outputs"}
ALLOWED["__main__"] = {"cli"}
# Units whose modules must not import MuJoCo or dm_control (the linear layer is fast to test on its own;
# controllers see observations, never the physics).
NO_PHYSICS = {"plant", "linear", "controllers", "scenario"}
PHYSICS_PACKAGES = {"mujoco", "dm_control"}


def _module_name(path: Path) -> str:
    parts = path.relative_to(ROOT).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _unit(module: str) -> str | None:
    parts = module.split(".")
    if parts[0] == "controllers":
        return "controllers"
    if parts[0] != "auvmj" or len(parts) == 1:
        return None
    return parts[1]


def _sources():
    for path in sorted([*ROOT.glob("auvmj/**/*.py"), *ROOT.glob("controllers/**/*.py")]):
        yield path, _module_name(path), ast.parse(path.read_text(), filename=str(path))


def _imports(tree: ast.AST, module: str):
    """(imported module, names taken) of every import statement, relative imports resolved."""
    package = module if module.count(".") == 0 else module.rsplit(".", 1)[0]
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                yield alias.name, ()
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join([*anchor, base] if base else anchor)
            names = tuple(a.name for a in node.names)
            if base == "auvmj":  # from auvmj import scenario: the unit is the name
                for name in names:
                    yield f"auvmj.{name}", ()
            else:
                yield base, names


def _graph() -> dict[str, dict[str, set[str]]]:
    edges: dict[str, dict[str, set[str]]] = defaultdict(lambda: defaultdict(set))
    for path, module, tree in _sources():
        src = _unit(module) or module
        for target, _ in _imports(tree, module):
            dst = _unit(target)
            if dst is not None and dst != src and dst != "__version__":
                edges[src][dst].add(str(path.relative_to(ROOT)))
    return edges


def test_every_unit_is_in_the_table():
    units = {_unit(m) for _, m, _ in _sources()} - {None}
    assert units <= set(ALLOWED), f"units not in docs/architecture.md's table: {sorted(units - set(ALLOWED))}"


def test_imports_run_down_the_table():
    graph = _graph()
    for src, targets in sorted(graph.items()):
        print(src, "->", ", ".join(sorted(targets)))
    units = {_unit(m) for _, m, _ in _sources()} - {None}
    print(f"{len(units)} units, {sum(len(t) for t in graph.values())} import arrows between them")
    broken = [f"{src} -> {dst} ({', '.join(sorted(files))})"
              for src, targets in graph.items() for dst, files in targets.items()
              if dst not in ALLOWED.get(src, set())]
    assert not broken, "imports that break docs/architecture.md's rules:\n" + "\n".join(sorted(broken))


def test_no_import_circle_between_modules():
    modules = {m: tree for _, m, tree in _sources()}
    graph = {m: {t for t, _ in _imports(tree, m) if t in modules and t != m} for m, tree in modules.items()}
    # a package's face (__init__) re-exporting its own submodules is not a circle of jobs
    graph = {m: {t for t in ts if not m.startswith(t + ".")} for m, ts in graph.items()}
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(m: str) -> list[str] | None:
        state[m] = 1
        stack.append(m)
        for t in sorted(graph[m]):
            if state.get(t) == 1:
                return stack[stack.index(t):] + [t]
            if t not in state and (found := visit(t)):
                return found
        stack.pop()
        state[m] = 2
        return None

    for m in sorted(graph):
        if m not in state and (circle := visit(m)):
            raise AssertionError("import circle: " + " -> ".join(circle))


def test_no_private_name_crosses_a_module():
    crossing = []
    for path, module, tree in _sources():
        for target, names in _imports(tree, module):
            if _unit(target) is None or target == "__future__":
                continue
            crossing += [f"{path.relative_to(ROOT)}: from {target} import {n}" for n in names
                         if n.startswith("_") and not n.startswith("__")]
    assert not crossing, "private names imported across modules:\n" + "\n".join(crossing)


def test_no_physics_in_the_linear_layer_or_the_controllers():
    found = [f"{path.relative_to(ROOT)}: {target}" for path, module, tree in _sources()
             if _unit(module) in NO_PHYSICS
             for target, _ in _imports(tree, module) if target.split(".")[0] in PHYSICS_PACKAGES]
    assert not found, "MuJoCo imported where it must not be:\n" + "\n".join(found)


def test_the_rules_are_the_documented_ones():
    """docs/architecture.md names every unit of the table (so the page and the test cannot drift apart)."""
    page = (ROOT / "docs" / "architecture.md").read_text()
    missing = [u for u in ALLOWED if f"`{u}" not in page]
    assert not missing, f"units of the test's table missing from docs/architecture.md: {missing}"
