"""The package roots' API: what README.md's Python block imports exists there and is the submodules' own object."""

import importlib
import re
from pathlib import Path

import pytest

import model
import ocp

README = Path(__file__).resolve().parents[1] / "README.md"


@pytest.mark.parametrize("package", [model, ocp])
def test_every_exported_name_is_the_object_its_submodule_defines(package):
    assert len(set(package.__all__)) == len(package.__all__)
    for name in package.__all__:
        obj = getattr(package, name)
        home = getattr(obj, "__module__", None)
        if home is not None and home.startswith(package.__name__ + "."):      # functions and classes: their home
            assert getattr(importlib.import_module(home), name) is obj, name


def test_the_readme_python_block_imports_from_the_package_roots():
    block = re.search(r"## Python API.*?```python\n(.*?)```", README.read_text(), re.S).group(1)
    imports = [line.split("#")[0] for line in block.splitlines() if line.startswith(("from ", "import "))]
    assert imports and all(re.match(r"from (model|ocp) import ", line) for line in imports), imports
    namespace = {}
    exec("\n".join(imports), namespace)      # raises ImportError when the README names what is not exported
    names = {n.strip() for line in imports for n in line.split(" import ")[1].split(",")}
    assert names <= set(model.__all__) | set(ocp.__all__)
