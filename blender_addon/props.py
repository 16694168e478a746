"""Blender properties made from the declared generation options (posegen.options): the
panel's settings and the operators' redo-panel properties hold the same options with the
same defaults as `posegen generate` and the batch script."""
from __future__ import annotations

from collections.abc import Iterable

from bpy.props import BoolProperty, EnumProperty, FloatProperty, IntProperty, StringProperty

from posegen.options import Option


def blender_property(option: Option):
    """The bpy property of one option (a file option: a file path; an unset number: 0)."""
    common = {"name": option.label, "description": option.help}
    if option.kind == "bool":
        return BoolProperty(default=option.default, **common)
    if option.choices:
        return EnumProperty(items=[(c, c.upper() if len(c) <= 4 else c.capitalize(), "") for c in option.choices],
                            default=option.default, **common)
    limits = {k: v for k, v in (("min", option.minimum), ("max", option.maximum)) if v is not None}
    if option.kind == "int":
        return IntProperty(default=option.blender_default, **{k: int(v) for k, v in limits.items()}, **common)
    if option.kind == "float":
        return FloatProperty(default=option.blender_default, **limits, **common)
    subtype = "FILE_PATH" if option.kind == "file" else "NONE"
    return StringProperty(default=option.blender_default, subtype=subtype, **common)


def declare(cls: type, options: Iterable[Option], skip: Iterable[str] = ()) -> type:
    """Give a PropertyGroup or Operator class (before registration) one property per option."""
    skipped = set(skip)
    annotations = dict(getattr(cls, "__annotations__", {}))
    for o in options:
        if o.name not in skipped:
            annotations[o.name] = blender_property(o)
    cls.__annotations__ = annotations
    return cls


def values_of(holder, options: Iterable[Option], skip: Iterable[str] = ()) -> dict:
    """{name: value} of the options a settings group or an operator holds, as the pipeline takes them."""
    skipped = set(skip)
    return {o.name: o.from_blender(getattr(holder, o.name)) for o in options if o.name not in skipped}
