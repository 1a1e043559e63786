"""Size and structure of ``src/kincal``: the measurements issue 24 asks for, in one command.

Prints the number of lines, the modules over 600 lines, the functions over 80 lines of code
(docstring, comments and blank lines not counted), the import cycles (strongly connected
components of the module import graph, function-local imports included, since they hide
cycles rather than remove them) and the number of function-local imports::

    python tools/code_metrics.py [--src src/kincal]
"""

from __future__ import annotations

import argparse
import ast
import io
import sys
import tokenize
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def module_name(path: Path, root: Path) -> str:
    parts = list(path.relative_to(root.parent).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def code_lines(source: str) -> set[int]:
    """Line numbers that hold code (not blank, not only a comment)."""
    lines = set()
    for tok in tokenize.generate_tokens(io.StringIO(source).readline):
        if tok.type not in (tokenize.COMMENT, tokenize.NL, tokenize.NEWLINE, tokenize.INDENT,
                            tokenize.DEDENT, tokenize.ENDMARKER):
            lines.update(range(tok.start[0], tok.end[0] + 1))
    return lines


def long_functions(tree: ast.AST, source: str, limit: int) -> list[tuple[str, int, int]]:
    code = code_lines(source)
    found = []
    for node in ast.walk(tree):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            span = set(range(node.lineno, node.end_lineno + 1)) & code
            doc = node.body[0] if node.body and isinstance(node.body[0], ast.Expr) and \
                isinstance(getattr(node.body[0], "value", None), ast.Constant) and \
                isinstance(node.body[0].value.value, str) else None
            if doc is not None:
                span -= set(range(doc.lineno, doc.end_lineno + 1))
            if len(span) > limit:
                found.append((node.name, node.lineno, len(span)))
    return found


def imports_of(tree: ast.AST, name: str, is_package: bool, known: set[str]) -> tuple[set[str], int]:
    """Modules of ``known`` imported by the module ``name``, and how many imports are function-local."""
    targets, local = set(), 0
    package = name if is_package else name.rpartition(".")[0]
    for node in ast.walk(tree):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            local += sum(isinstance(n, (ast.Import, ast.ImportFrom)) for n in ast.walk(node))
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = package.split(".")
                anchor = anchor[:len(anchor) - node.level + 1]
                base = ".".join(anchor + ([base] if base else []))
            # ``from package import submodule`` depends on the submodule; ``from module import
            # name`` on the module.
            subs = [f"{base}.{a.name}" for a in node.names if f"{base}.{a.name}" in known]
            names = subs + ([base] if len(subs) < len(node.names) else [])
        else:
            continue
        for target in names:
            while target and target not in known:
                target = target.rpartition(".")[0]
            if target and target != name:
                targets.add(target)
    return targets, local


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components with more than one module (Tarjan)."""
    index, low, stack, on, out, counter = {}, {}, [], set(), [], [0]
    sys.setrecursionlimit(10000)

    def visit(v):
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in graph.get(v, ()):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def import_graph(root: Path) -> dict[str, set[str]]:
    """``{module: kincal modules it imports}`` for the package at ``root`` (function-local imports included)."""
    files = sorted(p for p in root.rglob("*.py") if "__pycache__" not in p.parts)
    known = {module_name(p, root) for p in files}
    graph = {}
    for path in files:
        name = module_name(path, root)
        graph[name] = imports_of(ast.parse(path.read_text(encoding="utf-8")), name, path.name == "__init__.py", known)[0]
    return graph


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--src", type=Path, default=REPO / "src" / "kincal")
    parser.add_argument("--module-limit", type=int, default=600)
    parser.add_argument("--function-limit", type=int, default=80)
    args = parser.parse_args(argv)
    root = args.src.resolve()
    files = sorted(p for p in root.rglob("*.py") if "__pycache__" not in p.parts)
    known = {module_name(p, root) for p in files}
    total, big, longs, graph, local_imports = 0, [], [], {}, 0
    for path in files:
        source = path.read_text(encoding="utf-8")
        n = source.count("\n")
        total += n
        rel = path.relative_to(root.parent)
        if n > args.module_limit:
            big.append((str(rel), n))
        tree = ast.parse(source)
        longs += [(str(rel), *f) for f in long_functions(tree, source, args.function_limit)]
        name = module_name(path, root)
        graph[name], local = imports_of(tree, name, path.name == "__init__.py", known)
        local_imports += local
    # A package importing its own submodules (``kincal.x`` -> ``kincal.x.y``) is not a cycle by
    # itself; a submodule importing its package's __init__ and back is.
    found = cycles(graph)
    print(f"{len(files)} modules, {total} lines in {root.relative_to(REPO) if root.is_relative_to(REPO) else root}")
    print(f"modules over {args.module_limit} lines: {len(big)}")
    for rel, n in sorted(big, key=lambda x: -x[1]):
        print(f"  {n:5d}  {rel}")
    print(f"functions over {args.function_limit} lines of code: {len(longs)}")
    for rel, fn, line, n in sorted(longs, key=lambda x: -x[3]):
        print(f"  {n:5d}  {rel}:{line} {fn}")
    print(f"import cycles (strongly connected groups of modules): {len(found)}")
    for comp in found:
        print("  " + " <-> ".join(comp))
    print(f"function-local imports: {local_imports}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
