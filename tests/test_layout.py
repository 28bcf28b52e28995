"""The seams stay where DESIGN.md draws them: layers import downward only, no workload imports
another workload, and the readout (tables, report) names no workload or axis: what it shows comes
from the specs stored with each run."""

from __future__ import annotations

import ast
from pathlib import Path

from gpgpu import workloads

ROOT = Path(__file__).resolve().parent.parent
PACKAGE = ROOT / "gpgpu"
# commands -> readout -> harness -> workloads -> backends; errors and plugins are shared by all
LAYERS = ["commands", "readout", "harness", "workloads", "backends"]


def imports(path: Path) -> list[str]:
    tree = ast.parse(path.read_text())
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.module:
            found.append(node.module)
            found.extend(f"{node.module}.{a.name}" for a in node.names)
        elif isinstance(node, ast.Import):
            found.extend(a.name for a in node.names)
    return [name for name in found if name.startswith("gpgpu.")]


def layer_of(module: str) -> str | None:
    parts = module.split(".")
    return parts[1] if len(parts) > 1 and parts[1] in LAYERS else None


def test_layers_import_only_downward():
    wrong = []
    for path in PACKAGE.rglob("*.py"):
        here = layer_of("gpgpu." + ".".join(path.relative_to(PACKAGE).with_suffix("").parts))
        if here is None:
            continue
        for module in imports(path):
            there = layer_of(module)
            if there is not None and LAYERS.index(there) < LAYERS.index(here):
                wrong.append(f"{path.relative_to(ROOT)} imports {module}")
    assert not wrong, "\n".join(wrong)


# gpgpu/workloads/shared holds pieces several workloads use (the uniform grid's build): it is no
# workload, any workload may import it, and it imports no workload itself
SHARED = "shared"


def test_no_workload_imports_another():
    wrong = []
    for folder in (PACKAGE / "workloads").iterdir():
        if not (folder / "__init__.py").exists():
            continue
        for path in folder.rglob("*.py"):
            for module in imports(path):
                parts = module.split(".")
                if len(parts) > 2 and parts[1] == "workloads" and (PACKAGE / "workloads" / parts[2]).is_dir() \
                        and parts[2] != folder.name and parts[2] != SHARED:
                    wrong.append(f"{path.relative_to(ROOT)} imports {module}")
    assert not wrong, "\n".join(wrong)


def test_shared_is_not_a_workload():
    shared = PACKAGE / "workloads" / SHARED
    assert (shared / "__init__.py").exists()
    assert SHARED not in workloads.names()
    assert not hasattr(__import__("gpgpu.workloads.shared", fromlist=["x"]), "WORKLOAD")


def string_constants(path: Path) -> set[str]:
    """String literals of a module, docstrings and comments aside."""
    tree = ast.parse(path.read_text())
    docstrings = {id(n.body[0].value) for n in ast.walk(tree)
                  if isinstance(n, (ast.Module, ast.FunctionDef, ast.ClassDef, ast.AsyncFunctionDef))
                  and n.body and isinstance(n.body[0], ast.Expr) and isinstance(n.body[0].value, ast.Constant)}
    return {n.value for n in ast.walk(tree)
            if isinstance(n, ast.Constant) and isinstance(n.value, str) and id(n) not in docstrings}


def test_readout_names_no_workload_or_axis():
    """No string in the readout is a workload's name, an axis name, or `axis=`: prose may say
    "input" or "ceiling" (the roofs), code may not key on them."""
    names = set(workloads.names())
    axes = {axis for name in [*names, workloads.CEILING] for axis in workloads.get(name).axes}
    wrong = []
    for path in [PACKAGE / "readout" / "tables.py", *(PACKAGE / "readout" / "report").glob("*.py")]:
        for text in string_constants(path):
            for word in names | axes:
                if text == word or f"{word}=" in text or (word in names and word in text.split()):
                    wrong.append(f"{path.relative_to(ROOT)}: {text!r} names {word!r}")
    assert not wrong, "\n".join(wrong)
