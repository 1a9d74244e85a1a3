"""The package's import graph between subpackages: no circles, and nothing downstream imports train.

The data flow is files -> data -> models -> train / removal -> export / eval; the graph is read
from the source with `ast` (imports inside functions count too: a lazy import is still an edge).

    python tests/test_import_graph.py   # prints the graph and per-package module / line counts
"""

from __future__ import annotations

import ast
import collections
import pathlib
import sys

PACKAGE = pathlib.Path(__file__).resolve().parent.parent / "dgan_jax"
# Packages that sit downstream of training and must never reach back into it.
DOWNSTREAM_OF_TRAIN = ("export", "eval", "removal", "segmentation", "checkpoints", "models", "data")
# Edges allowed against the data flow; none: the data pipeline gets the training clips'
# propagation prior as a function from its caller (`ClipSpec.prior_fn`).
KNOWN_EDGES: set[tuple[str, str]] = set()


def unit_of(module: str) -> str:
  """'dgan_jax.train.loop' -> 'train'; top-level modules ('dgan_jax.cli') are their own unit."""
  parts = module.split(".")
  return parts[1] if len(parts) > 1 else "dgan_jax"


def module_name(path: pathlib.Path) -> str:
  rel = path.relative_to(PACKAGE.parent).with_suffix("")
  parts = list(rel.parts)
  if parts[-1] == "__init__":
    parts.pop()
  return ".".join(parts)


def imported_modules(path: pathlib.Path) -> set[str]:
  """Every dgan_jax module `path` imports (absolute or relative), at any depth of the file."""
  tree = ast.parse(path.read_text(), filename=str(path))
  here = module_name(path).split(".")
  is_package = path.name == "__init__.py"
  found = set()
  for node in ast.walk(tree):
    if isinstance(node, ast.Import):
      found.update(a.name for a in node.names)
    elif isinstance(node, ast.ImportFrom):
      if node.level:
        base = here if is_package else here[:-1]
        base = base[: len(base) - node.level + 1]
        prefix = ".".join(base + ([node.module] if node.module else []))
      else:
        prefix = node.module or ""
      found.add(prefix)
      found.update(f"{prefix}.{a.name}" for a in node.names)
  return {m for m in found if m == "dgan_jax" or m.startswith("dgan_jax.")}


def package_graph() -> dict[str, set[str]]:
  """unit -> units it imports (self-edges dropped); top-level modules are units of their own."""
  modules = {module_name(p): p for p in PACKAGE.rglob("*.py")}
  graph = collections.defaultdict(set)
  for name, path in modules.items():
    src = _unit(name, modules)
    graph[src]
    for target in imported_modules(path):
      if target in modules or any(m.startswith(target + ".") for m in modules):
        dst = _unit(target, modules)
        if dst != src and dst != "dgan_jax":
          graph[src].add(dst)
  return dict(graph)


def _unit(name: str, modules) -> str:
  parts = name.split(".")
  if len(parts) == 1:
    return "dgan_jax"
  if len(parts) == 2 and not (PACKAGE / parts[1]).is_dir():
    return parts[1]  # a top-level module such as cli, config, losses
  return parts[1]


def find_cycle(graph: dict[str, set[str]]) -> list[str] | None:
  state, stack = {}, []

  def visit(node):
    state[node] = "open"
    stack.append(node)
    for nxt in sorted(graph.get(node, ())):
      if state.get(nxt) == "open":
        return stack[stack.index(nxt) :] + [nxt]
      if nxt not in state:
        cycle = visit(nxt)
        if cycle:
          return cycle
    state[node] = "done"
    stack.pop()
    return None

  for node in sorted(graph):
    if node not in state:
      cycle = visit(node)
      if cycle:
        return cycle
  return None


def module_graph() -> dict[str, set[str]]:
  modules = {module_name(p): p for p in PACKAGE.rglob("*.py")}
  return {
    name: {t for t in imported_modules(path) if t in modules and t != name}
    for name, path in modules.items()
  }


def package_sizes() -> dict[str, tuple[int, int]]:
  sizes = collections.defaultdict(lambda: [0, 0])
  for path in PACKAGE.rglob("*.py"):
    unit = _unit(module_name(path), {})
    key = unit if (PACKAGE / unit).is_dir() else "(top level)"
    sizes[key][0] += 1
    sizes[key][1] += len(path.read_text().splitlines())
  return {k: tuple(v) for k, v in sorted(sizes.items())}


def test_no_circle_between_subpackages():
  graph = package_graph()
  assert all(dst in graph[src] for src, dst in KNOWN_EDGES)  # drop the entry once it is gone
  graph = {src: {d for d in dsts if (src, d) not in KNOWN_EDGES} for src, dsts in graph.items()}
  assert find_cycle(graph) is None


def test_no_circle_between_modules_of_a_package():
  graph = module_graph()
  # Package __init__ files re-export their modules; a module importing its own package's
  # __init__ is the usual pattern, not a design circle, so those edges are left out.
  graph = {m: {t for t in ts if not m.startswith(t + ".")} for m, ts in graph.items()}
  assert find_cycle(graph) is None


def test_nothing_downstream_imports_train():
  graph = package_graph()
  upward = {(src, "train") for src in DOWNSTREAM_OF_TRAIN if "train" in graph.get(src, ())}
  assert not upward


def test_the_graph_reader_sees_edges():
  # The checks above are only as good as the reader: it must see a known edge and a lazy import.
  graph = package_graph()
  assert "models" in graph["train"]
  assert "data" in graph["cli"]  # cli imports data lazily, inside a function


if __name__ == "__main__":
  graph = package_graph()
  for unit in sorted(graph):
    print(f"{unit:>14} -> {', '.join(sorted(graph[unit])) or '-'}")
  print("package cycle:", find_cycle(graph))
  mg = {m: {t for t in ts if not m.startswith(t + ".")} for m, ts in module_graph().items()}
  print("module cycle:", find_cycle(mg))
  print(
    "upward edges into train:",
    sorted(s for s in DOWNSTREAM_OF_TRAIN if "train" in graph.get(s, ())),
  )
  total = [0, 0]
  for key, (n, lines) in package_sizes().items():
    print(f"{key:>14}: {n:3d} modules {lines:6d} lines")
    total[0] += n
    total[1] += lines
  print(f"{'total':>14}: {total[0]:3d} modules {total[1]:6d} lines")
  sys.exit(0)
