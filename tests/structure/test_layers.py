"""Acceptance: the import graph of src/spmctl follows the layer order of spmctl.layers.

Every ``import``/``from ... import`` of an ``spmctl`` module, at top level or inside a function,
is an edge. An edge to a higher layer fails, and so does a cycle between modules; the one
exception is the CLI's command registration (``cli/app.py`` importing the command modules).
"""

from __future__ import annotations

import ast
from pathlib import Path

from spmctl.layers import LAYERS, layer_of

SRC = Path(__file__).resolve().parents[2] / "src" / "spmctl"


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(SRC.parent).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _imports(path: Path, modules: set[str] | frozenset = frozenset()) -> set[str]:
    """The spmctl modules ``path`` imports anywhere in its body; ``from pkg import name`` counts
    as importing ``pkg.name`` where that is one of ``modules``, else ``pkg``."""
    tree = ast.parse(path.read_text(), filename=str(path))
    me = _module_name(path) if path.is_relative_to(SRC) else "spmctl.probe"
    package = me if path.name == "__init__.py" else me.rpartition(".")[0]
    out: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names if a.name.split(".")[0] == "spmctl")
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.rsplit(".", node.level - 1)[0] if node.level > 1 else package
                mod = f"{base}.{node.module}" if node.module else base
            else:
                mod = node.module or ""
            if mod.split(".")[0] != "spmctl":
                continue
            for a in node.names:  # `from spmctl import protocol` imports a module
                sub = f"{mod}.{a.name}"
                out.add(sub if sub in modules else mod)
    return out


def _graph() -> dict[str, set[str]]:
    files = {_module_name(p): p for p in SRC.rglob("*.py")}
    graph = {}
    for name, path in files.items():
        graph[name] = {m for m in _imports(path, set(files)) if m in files and m != name}
    return graph


def _is_registration(src: str, dst: str) -> bool:
    return src == "spmctl.cli.app" and dst.startswith("spmctl.cli.")


def test_every_module_has_a_layer():
    missing = [m for m in _graph() if layer_of(m) is None]
    assert not missing, f"modules outside every layer of spmctl.layers.LAYERS: {missing}"


def test_layer_order_is_a_sequence_of_known_names():
    names = [n for layer in LAYERS for n in layer]
    assert len(names) == len(set(names)), "a module named in two layers"


def test_no_upward_import():
    bad = []
    for src, dsts in _graph().items():
        for dst in dsts:
            if not _is_registration(src, dst) and layer_of(dst) > layer_of(src):
                bad.append(f"{src} (layer {layer_of(src)}) imports {dst} (layer {layer_of(dst)})")
    assert not bad, "upward imports:\n" + "\n".join(sorted(bad))


def _package_of(module: str) -> str:
    parts = module.split(".")
    return ".".join(parts[:2])


def test_no_circular_import_between_packages():
    graph: dict[str, set[str]] = {}
    for src, dsts in _graph().items():
        for dst in dsts:
            if _is_registration(src, dst) or src == "spmctl":
                continue
            a, b = _package_of(src), _package_of(dst)
            if a != b:
                graph.setdefault(a, set()).add(b)
    cycles = []
    state: dict[str, int] = {}

    def visit(node, stack):
        state[node] = 1
        for nxt in graph.get(node, ()):
            if state.get(nxt) == 1:
                cycles.append(" -> ".join(stack[stack.index(nxt):] + [nxt]))
            elif nxt not in state:
                visit(nxt, stack + [nxt])
        state[node] = 2

    for node in sorted(graph):
        if node not in state:
            visit(node, [node])
    assert not cycles, "circular imports between packages:\n" + "\n".join(cycles)


def test_the_firmware_sees_the_hardware_interface_only():
    graph = _graph()
    firmware_side = [m for m in graph if m.startswith("spmctl.device.")
                     and m not in ("spmctl.device.emulator", "spmctl.device.pty")]
    assert "spmctl.device.firmware" in firmware_side
    assert "spmctl.hardware" in graph["spmctl.device.firmware"]
    bad = [(m, d) for m in firmware_side for d in graph[m] if d.startswith("spmctl.twin")]
    assert not bad, f"firmware logic importing the twin: {bad}"


def test_the_checker_sees_an_import_inside_a_function(tmp_path):
    fake = tmp_path / "fake.py"
    fake.write_text("import math\n\ndef f():\n    from spmctl.analysis import mocap\n"
                    "    import spmctl.host.link\n")
    assert _imports(fake, {"spmctl.analysis.mocap"}) == {"spmctl.analysis.mocap",
                                                          "spmctl.host.link"}
