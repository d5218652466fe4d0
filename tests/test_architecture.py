"""The shape of the code: arrows point down, no cycles, short functions, one
source of truth. Read from the source with ``ast``, never by importing it."""
import ast
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("dbc", "drivers", "firmware", "hil_sim")
#: who may import whom: each layer only from those below it
LAYERS = {"dbc": set(), "drivers": {"dbc"}, "firmware": {"dbc", "drivers"},
          "hil_sim": {"dbc", "drivers", "firmware"}}


def _modules() -> dict[str, Path]:
    mods = {}
    for pkg in PACKAGES:
        for path in (ROOT / pkg).rglob("*.py"):
            parts = list(path.relative_to(ROOT).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts = parts[:-1]
            mods[".".join(parts)] = path
    return mods


MODULES = _modules()


def _imports(name: str, path: Path) -> set[str]:
    """Project modules ``name`` imports, anywhere in its body (functions included)."""
    is_pkg = path.name == "__init__.py"
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = name.split(".")
                base = base[: len(base) - node.level + (1 if is_pkg else 0)]
                module = ".".join(base + ([node.module] if node.module else []))
            else:
                module = node.module or ""
            # ``from pkg import sub`` imports the module pkg.sub when there is one
            targets = [f"{module}.{a.name}" if f"{module}.{a.name}" in MODULES else module for a in node.names]
        else:
            continue
        out.update(t for t in targets if t.split(".")[0] in PACKAGES)
    out.discard(name)
    return out


GRAPH = {name: _imports(name, path) for name, path in MODULES.items()}


def test_every_arrow_points_down():
    wrong = [f"{m} imports {t}" for m, targets in GRAPH.items() for t in targets
             if t.split(".")[0] != m.split(".")[0] and t.split(".")[0] not in LAYERS[m.split(".")[0]]]
    assert not wrong, wrong


def test_no_module_of_the_firmware_or_the_drivers_imports_the_simulator():
    offenders = [m for m, targets in GRAPH.items() if m.split(".")[0] in ("firmware", "drivers")
                 and any(t.split(".")[0] == "hil_sim" for t in targets)]
    assert not offenders


def test_no_import_cycles():
    # Tarjan's strongly connected components: any component of two or more is a cycle
    index, low, stack, on_stack, cycles = {}, {}, [], set(), []

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in GRAPH.get(v, ()):
            if w not in GRAPH:
                continue
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = set()
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.add(w)
                if w == v:
                    break
            if len(component) > 1:
                cycles.append(sorted(component))

    for v in GRAPH:
        if v not in index:
            visit(v)
    assert not cycles, cycles


def _functions(path: Path):
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            yield node.name, node.end_lineno - node.lineno + 1


def test_no_function_of_the_firmware_is_longer_than_80_lines():
    lengths = {f"{p.relative_to(ROOT)}:{n}": length for m, p in MODULES.items() if m.startswith("firmware")
               for n, length in _functions(p)}
    longest = max(lengths, key=lengths.get)
    assert lengths[longest] <= 80, f"{longest} has {lengths[longest]} lines"


def _function(path: Path, name: str) -> ast.FunctionDef:
    return next(n for n in ast.walk(ast.parse(path.read_text()))
                if isinstance(n, ast.FunctionDef) and n.name == name)


def test_the_period_reads_as_a_short_list_of_phases():
    step = _function(MODULES["firmware.cycle"], "_period")  # step: a pause first, then one period
    assert step.end_lineno - step.lineno + 1 <= 50
    called = [n.func.id for n in ast.walk(step) if isinstance(n, ast.Call) and isinstance(n.func, ast.Name)]
    for phase in ("sanitise", "estimate", "read_pendant", "supervise", "update_mode", "control",
                  "limit_commands", "outputs"):
        assert phase in called, phase
    run = _function(MODULES["firmware.service"], "run")
    assert run.end_lineno - run.lineno + 1 <= 20
    steps = {n.func.attr for n in ast.walk(run) if isinstance(n, ast.Call) and isinstance(n.func, ast.Attribute)}
    assert {"_wait_for_deadline", "_read", "_update", "_write", "_housekeeping", "_shutdown"} <= steps


def test_the_inputs_follow_the_sources_table():
    from firmware.inputs import SOURCES, CycleInputs
    from firmware.safety import Fault

    fields = list(CycleInputs.__dataclass_fields__)
    assert fields[1:1 + len(SOURCES)] == [s.field for s in SOURCES]  # inputs_from_receiver relies on it
    assert len({s.fault for s in SOURCES}) == len(SOURCES)
    assert all(Fault(s.fault).name.endswith("_TIMEOUT") for s in SOURCES)


def _product_sources():
    return [p for m, p in MODULES.items()]


@pytest.mark.parametrize("pattern, why", [
    (r"^\s*G\s*=\s*9\.8", "gravity is defined once, in firmware/units.py"),
    (r"0x080\b|SYNC_ID", "identifiers come from the DBC"),
    (r"[*/]\s*0\.002\b|0\.002\s*[*/]", "the period is the DBC's (drivers.dbc.PERIOD_S)"),
])
def test_one_source_of_truth(pattern, why):
    found = [f"{p.relative_to(ROOT)}:{i}" for p in _product_sources() if p.name != "units.py"
             for i, line in enumerate(p.read_text().splitlines(), 1)
             if re.search(pattern, line) and not line.lstrip().startswith("#") and "doc=" not in line
             and "experiments" not in p.parts]
    assert not found, f"{why}: {found}"
