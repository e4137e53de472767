"""The packages' layers, read from the source (pure AST, nothing imported): the config
library ``envs.typed_config`` imports no project module, ``envs`` no ``s2e_jax`` or
``experiments``, ``s2e_jax`` no ``experiments``, and the project's modules import each other
without cycles. Every import counts, module-level or inside a function, ``import x`` or
``from x import y``."""

from __future__ import annotations

import ast
import pathlib

ROOT = pathlib.Path(__file__).resolve().parents[1]
PACKAGES = ("envs", "s2e_jax", "experiments")

# Cycles left on purpose: each a sorted tuple of its modules, with the reason. A new cycle
# (or a known one that grows) fails the test.
ALLOWED: dict[tuple[str, ...], str] = {}


def _modules() -> dict[str, pathlib.Path]:
    """Dotted module name -> file, for every .py file of the packages."""
    out = {}
    for top in PACKAGES:
        for path in sorted((ROOT / top).rglob("*.py")):
            parts = list(path.relative_to(ROOT).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts.pop()
            out[".".join(parts)] = path
    return out


def _resolve(name: str, modules: dict[str, pathlib.Path]) -> str | None:
    """The project module ``name`` names (or the closest package above it), or None."""
    while name:
        if name in modules:
            return name
        name = name.rpartition(".")[0]
    return None


def _imports(module: str, path: pathlib.Path, modules: dict[str, pathlib.Path]) -> set[str]:
    """Every project module that ``module`` imports, anywhere in its file."""
    is_package = path.name == "__init__.py"
    package = module if is_package else module.rpartition(".")[0]
    found: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = package.split(".")
                anchor = anchor[:len(anchor) - (node.level - 1)]
                base = ".".join(anchor + ([base] if base else []))
            # `from pkg import mod` imports the module pkg.mod; `from mod import fn` only mod
            names = [f"{base}.{a.name}" if f"{base}.{a.name}" in modules else base
                     for a in node.names]
        else:
            continue
        for name in names:
            target = _resolve(name, modules)
            if target is not None and target != module:
                found.add(target)
    return found


def graph() -> dict[str, set[str]]:
    modules = _modules()
    return {m: _imports(m, p, modules) for m, p in modules.items()}


def _cycles(g: dict[str, set[str]]) -> list[tuple[str, ...]]:
    """The strongly connected components with more than one module (Tarjan), sorted."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    out = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(g[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(tuple(sorted(comp)))

    for v in sorted(g):
        if v not in index:
            visit(v)
    return sorted(out)


def _upward(g: dict[str, set[str]], lower: str, *upper: str) -> list[str]:
    def under(m: str, top: str) -> bool:
        return m == top or m.startswith(top + ".")

    return sorted(f"{m} -> {t}" for m, ts in g.items() if under(m, lower)
                  for t in ts if any(under(t, u) for u in upper))


def test_typed_config_is_a_leaf():
    assert _upward(graph(), "envs.typed_config", "envs", "s2e_jax", "experiments") == []


def test_envs_is_a_leaf():
    assert _upward(graph(), "envs", "s2e_jax", "experiments") == []


def test_s2e_jax_does_not_import_experiments():
    assert _upward(graph(), "s2e_jax", "experiments") == []


def test_no_import_cycles():
    g = graph()
    cycles = _cycles(g)
    new = [c for c in cycles if c not in ALLOWED]
    edges = [f"{m} -> {t}" for c in new for m in c for t in sorted(g[m]) if t in c]
    assert new == [], f"import cycles: {new}; their imports: {edges}"
    gone = [c for c in ALLOWED if c not in cycles]
    assert gone == [], f"ALLOWED lists cycles that no longer exist: {gone}"


def test_the_walk_sees_function_local_and_relative_imports(tmp_path):
    """The walk itself: a function-local ``from s2e_jax import run`` and relative imports."""
    modules = {"envs": tmp_path / "envs" / "__init__.py", "envs.a": tmp_path / "envs" / "a.py",
               "envs.b": tmp_path / "envs" / "b.py", "s2e_jax": tmp_path / "s2e_jax.py",
               "s2e_jax.run": tmp_path / "run.py"}
    src = ("import numpy\nfrom . import b\nfrom .b import x\n"
           "def f():\n    from s2e_jax import run\n    import envs.b as bb\n")
    (tmp_path / "envs").mkdir()
    modules["envs.a"].write_text(src)
    assert _imports("envs.a", modules["envs.a"], modules) == {"envs.b", "s2e_jax.run"}
    assert _cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [("a", "b", "c")]
