"""API hygiene: every public argument documented, unknown keywords rejected."""

import importlib
import inspect

import pytest

MODULES = ["toolkit", "toolkit.plants", "toolkit.sim", "toolkit.rc"]


def _public_callables():
    for modname in MODULES:
        mod = importlib.import_module(modname)
        for name in getattr(mod, "__all__", []):
            obj = getattr(mod, name)
            if inspect.isclass(obj) or inspect.isfunction(obj):
                yield f"{modname}.{name}", obj


def _documented(obj) -> str:
    doc = inspect.getdoc(obj) or ""
    if inspect.isclass(obj):
        doc += "\n" + (inspect.getdoc(obj.__init__) or "")
    return doc


@pytest.mark.parametrize("qualname, obj", list(_public_callables()))
def test_every_argument_is_documented(qualname, obj):
    target = obj.__init__ if inspect.isclass(obj) else obj
    try:
        sig = inspect.signature(target)
    except (TypeError, ValueError):
        return
    doc = _documented(obj)
    if "Parameters" not in doc and not [p for p in sig.parameters if p not in ("self",)]:
        return
    missing = [p for p in sig.parameters
               if p not in ("self", "args", "kwargs") and not p.startswith("_") and p not in doc]
    assert not missing, f"{qualname}: undocumented arguments {missing}"


def test_unknown_keywords_are_rejected():
    from toolkit.plants import Lorenz63
    from toolkit.rc import ESNController, ReservoirSpec

    with pytest.raises(TypeError):
        ReservoirSpec(N=10, spectral_radius=0.9)
    with pytest.raises(TypeError):
        ESNController(ReservoirSpec(), ridge=1e-6)
    with pytest.raises(TypeError):
        Lorenz63(sigma=10.0)
