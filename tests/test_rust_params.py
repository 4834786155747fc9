"""The parameter objects of the Rust boundary (``rust_tools.PlanParams``, ``MapParams``): each
class's settings are written once in Rust (``frozen_params!`` in ``rust_tools/src/py/params.rs``),
and these tests hold ``_core.pyi`` and ``graph.config`` to that one list."""

from __future__ import annotations

import ast
import inspect
import types
from pathlib import Path
from typing import Any

import numpy as np
import pytest

import rust_tools
from graph.config import MappingConfig

PYI = Path(rust_tools.__file__).with_name("_core.pyi")
CLASSES = [rust_tools.PlanParams, rust_tools.MapParams]


def _stub_class(name: str) -> ast.ClassDef:
    tree = ast.parse(PYI.read_text())
    return next(n for n in tree.body if isinstance(n, ast.ClassDef) and n.name == name)


def _kwonly(cls_def: ast.ClassDef, method: str) -> list[tuple[str, str]]:
    fn = next(n for n in cls_def.body if isinstance(n, ast.FunctionDef) and n.name == method)
    assert not fn.args.args[1:], f"{cls_def.name}.{method} takes only keyword arguments"
    return [(a.arg, ast.unparse(a.annotation) if a.annotation else "") for a in fn.args.kwonlyargs]


def _runtime_fields(cls: type) -> list[str]:
    """The constructor's keyword-only parameters, in order (from the class's text signature)."""
    params = inspect.signature(cls).parameters.values()
    assert all(
        p.kind is inspect.Parameter.KEYWORD_ONLY and p.default is inspect.Parameter.empty for p in params
    )
    return [p.name for p in params]


@pytest.mark.parametrize("cls", CLASSES, ids=lambda c: c.__name__)
def test_stub_agrees_with_the_one_field_list(cls: Any) -> None:
    """``__new__``, ``replace`` and the properties of the stub name exactly the runtime's
    fields, in the same order; each property's type is its constructor argument's."""
    fields = _runtime_fields(cls)
    stub = _stub_class(cls.__name__)
    new = _kwonly(stub, "__new__")
    assert [n for n, _ in new] == fields
    replace = _kwonly(stub, "replace")
    assert replace == [(n, f"{t} | None") for n, t in new]
    assert [p.name for p in inspect.signature(cls.replace).parameters.values() if p.name != "self"] == fields
    props = {
        n.name: ast.unparse(n.returns) if n.returns else ""
        for n in stub.body
        if isinstance(n, ast.FunctionDef) and any(ast.unparse(d) == "property" for d in n.decorator_list)
    }
    assert props == dict(new)
    getters = [n for n, v in vars(cls).items() if isinstance(v, types.GetSetDescriptorType)]
    assert sorted(getters) == sorted(fields)


@pytest.mark.parametrize("cls", CLASSES, ids=lambda c: c.__name__)
def test_frozen_replace_eq_repr(cls: type) -> None:
    """Equality by value, ``replace`` changes exactly what it names, the repr lists every
    field, and the object is frozen."""
    cfg = MappingConfig()
    p = cfg.plan_params() if cls is rust_tools.PlanParams else cfg.map_params()
    fields = _runtime_fields(cls)
    assert cls(**{f: getattr(p, f) for f in fields}) == p
    name = fields[1]
    value = getattr(p, name)
    q = p.replace(**{name: value * 2})
    assert getattr(q, name) == value * 2 and q != p and q.replace(**{name: value}) == p
    assert all(getattr(q, f) == getattr(p, f) for f in fields if f != name)
    assert repr(p).startswith(cls.__name__ + "(") and all(f"{f}=" in repr(p) for f in fields)
    with pytest.raises(AttributeError):
        setattr(p, name, value)
    with pytest.raises(TypeError):
        cls(**{f: getattr(p, f) for f in fields[1:]})  # every field is required


def test_map_params_carry_every_mapping_setting() -> None:
    """``MappingConfig.map_params()`` copies each map setting of the section (non-default values,
    so a setting left at a default would show), per feature dimension, cached; the map keeps
    them; a setting out of its domain is refused by both constructors."""
    names = {"tile_size": "tile_cells"}
    fields = [f for f in _runtime_fields(rust_tools.MapParams) if f != "feature_dim"]
    base = MappingConfig()
    bumped = {"resolution_m": 0.1, "lambda_occ": 0.9, "occ_threshold_logodds": 0.5, "free_margin_rel": 0.2}
    cfg = base.model_copy(
        update={names.get(f, f): bumped.get(f, getattr(base, names.get(f, f)) + 1) for f in fields}
    )
    p = cfg.map_params(3)
    for f in fields:
        assert getattr(p, f) == pytest.approx(getattr(cfg, names.get(f, f))), f
    assert p.feature_dim == 3 and cfg.map_params(3) is p and cfg.map_params().feature_dim == 0
    m = rust_tools.GlobalMap(p)
    assert m.params == p and m.resolution_m == pytest.approx(0.1) and m.tile_size == p.tile_size
    m.integrate(
        np.zeros((1, 3), np.float32), np.ones(1, np.float32), 0.0, features=np.ones((1, 3), np.float32)
    )
    with pytest.raises(rust_tools.InvalidValueError):
        p.replace(lambda_occ=0.0)
    with pytest.raises(rust_tools.InvalidValueError):
        rust_tools.MapParams(
            **{f: getattr(p, f) for f in _runtime_fields(rust_tools.MapParams)} | {"tile_size": 0}
        )


def test_integrate_stats_are_typed() -> None:
    """``integrate`` returns ``IntegrateStats``; ``as_dict`` gives the six counts in order."""
    m = rust_tools.GlobalMap(MappingConfig().map_params())
    pts = np.array([[0.0, 0.0, 0.0], [0.5, 0.8, 0.0], [0.0, 2.5, 0.0]], np.float32)
    s = m.integrate(pts, np.ones(3, np.float32), 0.0)
    assert isinstance(s, rust_tools.IntegrateStats)
    assert (s.points_ground, s.points_obstacle, s.points_ignored, s.cells_updated, s.cells_freed) == (
        1,
        1,
        1,
        2,
        0,
    )
    assert list(s.as_dict()) == [
        "points_ground",
        "points_obstacle",
        "points_ignored",
        "points_out_of_range",
        "cells_updated",
        "cells_freed",
    ]
    assert s == m.integrate(pts + 10.0 * np.array([1, 0, 0], np.float32), np.ones(3, np.float32), 0.0)
