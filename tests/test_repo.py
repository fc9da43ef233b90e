"""The repository keeps its promises: CI runs the README's test command, and the scripts run headless."""

from __future__ import annotations

import ast
import functools
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def readme_commands() -> list[str]:
    text = (ROOT / "README.md").read_text()
    return [b.strip() for b in re.findall(r"```bash\n(.*?)```", text, flags=re.S)][:2]


def test_readme_opens_with_main_job_and_test_command() -> None:
    main_job, tests = readme_commands()
    assert "pip install" in main_job and "mavlift " in main_job
    assert "pip install" in tests and "pytest" in tests


def test_ci_runs_the_readme_test_command_verbatim() -> None:
    ci = (ROOT / ".ci" / "run").read_text()
    assert readme_commands()[1] in ci.splitlines()


@pytest.mark.slow
def test_bench_sim_runs_headless_small() -> None:
    r = subprocess.run([sys.executable, str(ROOT / "scripts" / "bench_sim.py"), "--n", "8", "--loop-n", "2",
                        "--repeat", "1"], capture_output=True, text=True, timeout=600)  # fmt: skip
    assert r.returncode == 0, r.stderr
    assert (
        "speed-up vs the numpy solve_ivp baseline" in r.stdout and "batch vs single runs max |diff| 0.0e+00" in r.stdout
    )
    # The figures come with the conditions they were measured under (issue 13).
    assert "conditions before:" in r.stdout and "conditions after:" in r.stdout and "load average" in r.stdout


def test_readme_layout_names_every_module_package_script_and_doc() -> None:
    text = (ROOT / "README.md").read_text()
    layout = re.search(r"## Layout\n\n```\n(.*?)```", text, flags=re.S)
    assert layout, "README has a Layout block"
    named = set(re.findall(r"[\w.]+/?", layout.group(1)))
    pkg = ROOT / "src" / "mavlift"
    want = [p.name for p in pkg.glob("*.py") if p.name not in ("__init__.py", "__main__.py")]
    want += [f"{p.name}/" for p in pkg.iterdir() if p.is_dir() and p.name != "__pycache__"]
    want += [p.name for p in (ROOT / "scripts").iterdir() if p.is_file()]
    want += [p.name for p in (ROOT / "docs").glob("*.md")] + ["results/", "sim_plant/", "configs/", "tests/"]
    missing = sorted(w for w in want if w not in named)
    assert not missing, f"README's Layout omits {missing}"


# --- layers and import cycles (issue 20) ---------------------------------------------------------------------

#: Packages of pure code (math, values, rules: no socket, no process, no clock): they import nothing of the bridge,
#: the links, the backends or the command line, so the offline simulator and its tests never load those.
PURE = ("mavlift.model", "mavlift.control", "mavlift.sim", "mavlift.estimation", "mavlift.rules")
#: What pure code must not reach, even through another module or a type-only import.
NOT_PURE = ("mavlift.offboard", "mavlift.link", "mavlift.backends", "mavlift.runlog", "mavlift.cli", "mavlift.viz",
            "sim_plant")  # fmt: skip


@functools.cache
def _parsed(path: Path) -> ast.Module:
    """A source file's syntax tree, parsed once for the checks below."""
    return ast.parse(path.read_text())


def _modules() -> dict[str, Path]:
    """Every module of mavlift and sim_plant by dotted name (a package by its own name)."""
    out = {}
    for top, base in (("mavlift", ROOT / "src" / "mavlift"), ("sim_plant", ROOT / "sim_plant")):
        for p in base.rglob("*.py"):
            parts = (top, *p.relative_to(base).with_suffix("").parts)
            out[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = p
    return out


def _imports(name: str, path: Path, mods: dict[str, Path], *, typing_too: bool) -> set[str]:
    """The project modules ``name`` imports, at module level or inside functions (both run), and with
    ``typing_too`` those under ``if TYPE_CHECKING:``. ``from pkg import sub`` counts as the submodule ``sub``; the
    packages above a module (run by Python before it) are not edges."""
    found: set[str] = set()
    is_pkg = path.name == "__init__.py"

    def visit(nodes: list[ast.stmt]) -> None:
        for n in nodes:
            if isinstance(n, ast.If) and "TYPE_CHECKING" in ast.unparse(n.test) and not typing_too:
                visit(n.orelse)
                continue
            if isinstance(n, ast.Import):
                found.update(a.name for a in n.names)
            elif isinstance(n, ast.ImportFrom):
                base = n.module or ""
                if n.level:
                    pkg = name.split(".")[: len(name.split(".")) - (0 if is_pkg else 1) - (n.level - 1)]
                    base = ".".join([*pkg, *([base] if base else [])])
                subs = {f"{base}.{a.name}" for a in n.names} & mods.keys()
                found.update(subs or {base})
            for child in ast.iter_child_nodes(n):
                if isinstance(child, ast.stmt):
                    visit([child])

    visit(_parsed(path).body)
    resolved = set()
    for m in found:
        while m and m not in mods:  # ``import a.b.c`` of a name inside a module: the module
            m = m.rpartition(".")[0]
        if m and m != name and not name.startswith(m + "."):
            resolved.add(m)
    return resolved


def test_pure_packages_import_nothing_of_the_bridge_links_backends_or_cli() -> None:
    mods = _modules()
    graph = {n: _imports(n, p, mods, typing_too=True) for n, p in mods.items()}
    bad = []
    for start in (n for n in mods if any(n == p or n.startswith(p + ".") for p in PURE)):
        seen, todo, via = {start}, [start], {start: start}
        while todo:
            m = todo.pop()
            for dep in graph[m]:
                if dep not in seen:
                    seen.add(dep)
                    via[dep] = m
                    todo.append(dep)
        for m in sorted(seen):
            if any(m == f or m.startswith(f + ".") for f in NOT_PURE):
                chain = [m]
                while chain[-1] != start:
                    chain.append(via[chain[-1]])
                bad.append(" -> ".join(reversed(chain)))
                break
    assert not bad, "pure code reaches the bridge:\n" + "\n".join(bad)


def test_no_import_cycle_at_run_time() -> None:
    # Module-level and function-level imports both run; a cycle hidden by a lazy import is still a cycle
    # (``link.wire`` <-> ``link.signing`` was one). Type-only imports do not run.
    mods = _modules()
    graph = {n: _imports(n, p, mods, typing_too=False) for n, p in mods.items()}
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    cycles = []

    def strong(v: str) -> None:  # Tarjan's strongly connected components
        index[v] = low[v] = len(index)
        stack.append(v)
        for w in graph[v]:
            if w not in index:
                strong(w)
                low[v] = min(low[v], low[w])
            elif w in stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while (w := stack.pop()) != v:
                comp.append(w)
            if comp:
                cycles.append(sorted([v, *comp]))

    for v in sorted(graph):
        if v not in index:
            strong(v)
    assert not cycles, f"import cycles: {cycles}"


# --- sizes (issue 20) ------------------------------------------------------------------------------------------

MAX_MODULE_LINES = 600
MAX_CLASS_LINES = 300
#: Classes still over the limit, split next (issue 20), each held to its size today so that none grows meanwhile.
CLASSES_LEFT = {
    "src/mavlift/offboard/loop.py:ControlLoop": 397,
    "sim_plant/autopilot.py:Autopilot": 441,
    "sim_plant/server.py:Server": 391,
}


def test_no_module_over_600_lines_and_no_class_over_300() -> None:
    over = []
    for base in (ROOT / "src", ROOT / "sim_plant"):
        for p in sorted(base.rglob("*.py")):
            rel = p.relative_to(ROOT).as_posix()
            if (n := len(p.read_text().splitlines())) > MAX_MODULE_LINES:
                over.append(f"{rel}: {n} lines (at most {MAX_MODULE_LINES})")
            for node in ast.walk(_parsed(p)):
                if isinstance(node, ast.ClassDef):
                    n = (node.end_lineno or node.lineno) - node.lineno + 1
                    limit = CLASSES_LEFT.get(f"{rel}:{node.name}", MAX_CLASS_LINES)
                    if n > limit:
                        over.append(f"{rel}: class {node.name} {n} lines (at most {limit})")
    assert not over, "split by responsibility: " + "; ".join(over)
