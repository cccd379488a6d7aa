"""The layers of docs/architecture.md hold: every module of dr2_lite is in exactly one layer, imports only from
its own layer or lower ones (module-level and function-level imports alike), and no modules import one
another in a circle at module level. Imports are read with ``ast``; nothing is imported."""
import ast
import re
import sys
from pathlib import Path

ROOT = Path(__file__).parents[1]
PACKAGE = ROOT / "dr2_lite"
DOC = ROOT / "docs" / "architecture.md"

EXCEPTIONS = {
}
"""Imports that go upward today, ``(importer, imported): why, and what removes it``."""


def module_name(path: Path) -> str:
    """``agents.sac`` for dr2_lite/agents/sac.py, ``agents`` for agents/__init__.py, ``__init__`` for the package's."""
    parts = list(path.relative_to(PACKAGE).with_suffix("").parts)
    if parts[-1] == "__init__" and len(parts) > 1:
        parts = parts[:-1]
    return ".".join(parts)


MODULES = {module_name(p): p for p in sorted(PACKAGE.rglob("*.py"))}


def read_layers() -> list[tuple[str, list[str]]]:
    """``[(layer name, [table entries])]``, bottom first, from the table between docs/architecture.md's
    ``<!-- layers`` and ``<!-- /layers -->`` markers."""
    text = DOC.read_text()
    table = text[text.index("<!-- layers"):text.index("<!-- /layers -->")]
    rows = [line.split("|")[1:3] for line in table.splitlines() if line.startswith("|")]
    return [(name.strip(), re.findall(r"`([\w.]+)`", cell)) for name, cell in rows[2:]]  # past header and rule


LAYERS = read_layers()


def layer_of(module: str) -> list[int]:
    """Indices of the layers whose entries hold ``module`` (``agents`` holds every ``agents.*``)."""
    return [i for i, (_, entries) in enumerate(LAYERS)
            if any(module == e or module.startswith(e + ".") for e in entries)]


def imports(module: str) -> list[tuple[str, int, bool]]:
    """``(imported dr2_lite module, line, at module level)`` for every import of ``module`` that names one of
    ours; ``from .x import y`` counts as importing ``x.y`` where that is a module, else ``x``. Module level:
    not inside a function (what runs when the module is imported)."""
    path = MODULES[module]
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    package = "" if module == "__init__" else package
    found = []

    def target(name: str) -> str | None:
        while name and name not in MODULES:
            name = name.rpartition(".")[0]
        return name or None

    def visit(node, top: bool) -> None:
        for child in ast.iter_child_nodes(node):
            at_top = top and not isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda))
            names = []
            if isinstance(child, ast.Import):
                names = [a.name.removeprefix("dr2_lite").lstrip(".") or "__init__" for a in child.names
                         if a.name == "dr2_lite" or a.name.startswith("dr2_lite.")]
            elif isinstance(child, ast.ImportFrom):
                if child.level:
                    base = package.split(".") if package else []
                    base = base[:len(base) - (child.level - 1)] if child.level > 1 else base
                    stem = ".".join(base + ([child.module] if child.module else []))
                elif child.module and (child.module == "dr2_lite" or child.module.startswith("dr2_lite.")):
                    stem = child.module.removeprefix("dr2_lite").lstrip(".")
                else:
                    stem = None
                if stem is not None:
                    names = [f"{stem}.{a.name}".lstrip(".") if f"{stem}.{a.name}".lstrip(".") in MODULES
                             else (stem or "__init__") for a in child.names]
            for name in names:
                resolved = target(name)
                if resolved is not None and resolved != module:
                    found.append((resolved, child.lineno, at_top))
            visit(child, at_top)

    visit(ast.parse(path.read_text()), True)
    return found


def where(module: str) -> str:
    return str(MODULES[module].relative_to(ROOT))


def test_every_module_is_in_exactly_one_layer():
    assert [name for name, _ in LAYERS][:1] == ["1. maths"] and len(LAYERS) == 6, LAYERS
    problems = [f"{where(m)} is in no layer of docs/architecture.md" for m in MODULES if not layer_of(m)]
    problems += [f"{where(m)} is in {len(layer_of(m))} layers of docs/architecture.md" for m in MODULES
                 if len(layer_of(m)) > 1]
    listed = [e for _, entries in LAYERS for e in entries]
    problems += [f"docs/architecture.md lists {e!r}, which is no module of dr2_lite" for e in listed
                 if e not in MODULES]
    problems += [f"docs/architecture.md lists {e!r} twice" for e in set(listed) if listed.count(e) > 1]
    assert not problems, "\n".join(problems)


def upward_imports() -> dict[tuple[str, str], str]:
    """``{(importer, imported): message}`` for every import into a higher layer, the importer being the
    table's entry (``agents`` for the registry, ``agents.svea`` for one agent)."""
    out = {}
    for module in MODULES:
        if len(layer_of(module)) != 1:
            continue  # test_every_module_is_in_exactly_one_layer names it
        (mine,) = layer_of(module)
        for imported, line, _ in imports(module):
            theirs = layer_of(imported)
            if len(theirs) == 1 and theirs[0] > mine:
                theirs = theirs[0]
                out[module, imported] = (f"{where(module)}:{line} imports dr2_lite.{imported} (layer "
                                         f"{LAYERS[theirs][0]}) from layer {LAYERS[mine][0]}")
    return out


def test_no_module_imports_from_a_higher_layer():
    upward = upward_imports()
    problems = [message for pair, message in upward.items() if pair not in EXCEPTIONS]
    problems += [f"EXCEPTIONS lists {a} -> {b}, which no longer imports upward: remove it from "
                 f"tests/test_architecture.py" for a, b in EXCEPTIONS if (a, b) not in upward]
    assert not problems, "\n".join(problems)


def import_cycle(module_level_only: bool) -> list[str] | None:
    """A cycle of imports among dr2_lite's modules, as a path ``[a, b, ..., a]`` (those at module level only,
    or all of them), or None."""
    graph = {m: sorted({t for t, _, top in imports(m) if top or not module_level_only}) for m in MODULES}
    state, stack = {}, []

    def visit(m):
        state[m] = "open"
        stack.append(m)
        for n in graph[m]:
            if state.get(n) == "open":
                return stack[stack.index(n):] + [n]
            if n not in state and (cycle := visit(n)):
                return cycle
        state[m] = "done"
        stack.pop()
        return None

    for m in graph:
        if m not in state and (cycle := visit(m)):
            return cycle
    return None


def test_no_module_level_import_cycle():
    cycle = import_cycle(module_level_only=True)
    assert cycle is None, "module-level import cycle: " + " -> ".join(cycle)


def test_no_import_cycle_hidden_in_a_function():
    """Nor a circle closed by an import inside a function: cli <-> sweep_cli and envs <-> lab were such circles
    (each closed inside a function), which the module-level check alone does not see."""
    cycle = import_cycle(module_level_only=False)
    assert cycle is None, "import cycle (counting imports inside functions): " + " -> ".join(cycle)


# ---- the checks themselves, on hand-made cases (a test that cannot fail would prove nothing) ----

def test_relative_and_absolute_imports_resolve_to_modules(tmp_path, monkeypatch):
    pkg = tmp_path / "dr2_lite"
    (pkg / "agents").mkdir(parents=True)
    (pkg / "__init__.py").write_text("from . import low\n")
    (pkg / "low.py").write_text("def f():\n    from .high import g\n    import dr2_lite.mid\n")
    (pkg / "mid.py").write_text("from dr2_lite.low import f\nfrom .agents.one import X\n")
    (pkg / "high.py").write_text("from .mid import f\n")
    (pkg / "agents" / "__init__.py").write_text("from .one import X\nfrom ..low import f\n")
    (pkg / "agents" / "one.py").write_text("from .. import low\ndef g():\n    import dr2_lite\n")
    here = sys.modules[__name__]
    monkeypatch.setattr(here, "PACKAGE", pkg)
    monkeypatch.setattr(here, "ROOT", tmp_path)
    monkeypatch.setattr(here, "MODULES", {module_name(p): p for p in sorted(pkg.rglob("*.py"))})
    assert set(MODULES) == {"__init__", "low", "mid", "high", "agents", "agents.one"}
    assert imports("__init__") == [("low", 1, True)]
    assert imports("low") == [("high", 2, False), ("mid", 3, False)]
    assert imports("mid") == [("low", 1, True), ("agents.one", 2, True)]
    assert imports("agents") == [("agents.one", 1, True), ("low", 2, True)]
    assert imports("agents.one") == [("low", 1, True), ("__init__", 3, False)]
    monkeypatch.setattr(here, "LAYERS", [("1. low", ["low"]), ("2. mid", ["mid", "agents"]),
                                         ("3. high", ["high", "__init__"])])
    assert layer_of("agents.one") == [1] and layer_of("high") == [2]
    assert set(upward_imports()) == {("low", "high"), ("low", "mid"), ("agents.one", "__init__")}  # in functions too
    assert import_cycle(module_level_only=True) is None  # the imports in functions run only when those are called
    # ... but they close circles: low -> high -> mid -> low (low's import of high is inside f)
    assert import_cycle(module_level_only=False) == ["__init__", "low", "high", "mid", "agents.one", "__init__"]
    (pkg / "low.py").write_text("from .mid import z\n")
    assert import_cycle(module_level_only=True) == ["low", "mid", "agents.one", "low"]
