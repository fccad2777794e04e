"""ROS 1 message classes generated at import time from ``.msg``/``.srv``/``.action`` files.

A meta-path finder serves ``<package>.msg`` and ``<package>.srv`` for every package folder
it is given. Field names, types, order, constants and defaults come from the definitions,
as genpy generates them (ros/genpy: a message takes all fields positionally or by keyword,
unset fields take their type's zero; fixed-size arrays default to that many zeros).
"""

from __future__ import annotations

import importlib.abc
import importlib.machinery
import re
import sys
import types
from collections.abc import Iterable
from pathlib import Path
from typing import Any

PRIMITIVE_DEFAULTS: dict[str, Any] = {
    "bool": False,
    "byte": 0,
    "char": 0,
    "int8": 0,
    "uint8": 0,
    "int16": 0,
    "uint16": 0,
    "int32": 0,
    "uint32": 0,
    "int64": 0,
    "uint64": 0,
    "float32": 0.0,
    "float64": 0.0,
    "string": "",
}
_STRING_CONSTANT = re.compile(r"^\s*string\s+\w+\s*=")
_FIELD = re.compile(r"^([A-Za-z0-9_/]+)(\[(\d*)\])?\s+([A-Za-z_][A-Za-z0-9_]*)\s*(=\s*(.*))?$")


class Message:
    """Base of every generated message: fields in ``__slots__``, genpy's constructor."""

    __slots__: tuple[str, ...] = ()
    _type = ""
    _field_types: tuple[tuple[str, str, int | None], ...] = ()  # (type, name, array length)

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        names = self.__slots__
        if args and kwargs:
            raise TypeError(f"{self._type}: give the fields positionally or by name, not both")
        if len(args) > len(names):
            raise TypeError(f"{self._type} takes {len(names)} fields, {len(args)} given")
        for name in kwargs:
            if name not in names:
                raise AttributeError(f"{self._type} has no field {name!r}")
        values = dict(zip(names, args, strict=False)) | kwargs
        for field_type, name, length in self._field_types:
            setattr(self, name, values[name] if name in values else default(field_type, length))

    def __eq__(self, other: object) -> bool:
        return type(other) is type(self) and all(
            getattr(self, n) == getattr(other, n) for n in self.__slots__
        )

    def __repr__(self) -> str:
        fields = ", ".join(f"{n}={getattr(self, n)!r}" for n in self.__slots__)
        return f"{self._type}({fields})"


_REGISTRY: dict[str, type] = {}
_ROOTS: dict[str, Path] = {}


def default(field_type: str, length: int | None) -> Any:
    """The value genpy gives an unset field (length: None scalar, -1 variable, N fixed)."""
    if length == -1:
        return []
    if length is not None:
        return [default(field_type, None) for _ in range(length)]
    if field_type in PRIMITIVE_DEFAULTS:
        return PRIMITIVE_DEFAULTS[field_type]
    if field_type in ("time", "duration"):
        import rospy

        return rospy.Time() if field_type == "time" else rospy.Duration()
    return message_class(field_type)()


def _parse(text: str, package: str) -> tuple[list[tuple[str, str, int | None]], dict[str, Any]]:
    fields: list[tuple[str, str, int | None]] = []
    constants: dict[str, Any] = {}
    for raw in text.splitlines():
        # a string constant's value runs to the line's end, '#' included (genmsg); any
        # other line ends at its comment
        line = raw.strip() if _STRING_CONSTANT.match(raw) else raw.split("#", 1)[0].strip()
        if not line:
            continue
        match = _FIELD.match(line)
        if match is None:
            raise ValueError(f"cannot parse message line {raw!r} in {package}")
        field_type, array, size, name, constant, value = match.groups()
        if field_type == "Header":
            field_type = "std_msgs/Header"
        elif field_type not in PRIMITIVE_DEFAULTS and field_type not in ("time", "duration"):
            field_type = field_type if "/" in field_type else f"{package}/{field_type}"
        if constant is not None:
            value = value.split("#", 1)[0].strip() if field_type != "string" else value
            constants[name] = value if field_type == "string" else _number(value)
            continue
        fields.append((field_type, name, (int(size) if size else -1) if array else None))
    return fields, constants


def _number(text: str) -> int | float:
    try:
        return int(text)
    except ValueError:
        return float(text)


def _build(full_name: str, text: str) -> type:
    package, name = full_name.split("/")
    field_types, constants = _parse(text, package)
    namespace: dict[str, Any] = {
        "__slots__": tuple(n for _, n, _ in field_types),
        "_type": full_name,
        "_field_types": tuple(field_types),
        "_full_text": text,
        **constants,
    }
    return type(name, (Message,), namespace)


def message_class(full_name: str) -> type:
    """The class of ``package/Name``, generated from its definition on first use."""
    if full_name not in _REGISTRY:
        package, name = full_name.split("/")
        path = _ROOTS[package] / "msg" / f"{name}.msg"
        _REGISTRY[full_name] = _build(full_name, path.read_text())
    return _REGISTRY[full_name]


def _action_classes(package: str, name: str, text: str) -> dict[str, type]:
    """genmsg's seven classes of one action (actionlib_msgs' wrappers around the three)."""
    goal, result, feedback = (part.strip("\n") for part in re.split(r"^---\s*$", text, flags=re.M))
    classes = {
        f"{name}Goal": _build(f"{package}/{name}Goal", goal),
        f"{name}Result": _build(f"{package}/{name}Result", result),
        f"{name}Feedback": _build(f"{package}/{name}Feedback", feedback),
    }
    for cls_name, cls in classes.items():
        _REGISTRY[f"{package}/{cls_name}"] = cls
    wrappers = {
        "ActionGoal": "Header header\nactionlib_msgs/GoalID goal_id\n{n}Goal goal",
        "ActionResult": "Header header\nactionlib_msgs/GoalStatus status\n{n}Result result",
        "ActionFeedback": "Header header\nactionlib_msgs/GoalStatus status\n{n}Feedback feedback",
    }
    for suffix, template in wrappers.items():
        full = f"{package}/{name}{suffix}"
        classes[f"{name}{suffix}"] = _REGISTRY[full] = _build(full, template.format(n=name))
    action = (
        f"{name}ActionGoal action_goal\n{name}ActionResult action_result\n"
        f"{name}ActionFeedback action_feedback"
    )
    classes[f"{name}Action"] = _REGISTRY[f"{package}/{name}Action"] = _build(
        f"{package}/{name}Action", action
    )
    return classes


def _service_classes(package: str, name: str, text: str) -> dict[str, type]:
    request, response = (part.strip("\n") for part in re.split(r"^---\s*$", text, flags=re.M))
    request_cls = _build(f"{package}/{name}Request", request)
    response_cls = _build(f"{package}/{name}Response", response)
    service = type(
        name,
        (),
        {
            "_type": f"{package}/{name}",
            "_request_class": request_cls,
            "_response_class": response_cls,
        },
    )
    return {name: service, f"{name}Request": request_cls, f"{name}Response": response_cls}


def _module(package: str, kind: str) -> types.ModuleType:
    root = _ROOTS[package]
    module = types.ModuleType(f"{package}.{kind}")
    module.__file__ = str(root / kind)
    if kind == "msg":
        for path in sorted((root / "msg").glob("*.msg")):
            setattr(module, path.stem, message_class(f"{package}/{path.stem}"))
        for path in sorted((root / "action").glob("*.action")):
            for cls_name, cls in _action_classes(package, path.stem, path.read_text()).items():
                setattr(module, cls_name, cls)
    else:
        for path in sorted((root / "srv").glob("*.srv")):
            for cls_name, cls in _service_classes(package, path.stem, path.read_text()).items():
                setattr(module, cls_name, cls)
    return module


class _Finder(importlib.abc.MetaPathFinder, importlib.abc.Loader):
    def find_spec(self, fullname: str, path: Any, target: Any = None) -> Any:
        parts = fullname.split(".")
        if (
            parts[0] not in _ROOTS
            or len(parts) > 2
            or (
                len(parts) == 2
                and parts[1]
                not in (
                    "msg",
                    "srv",
                )
            )
        ):
            return None
        return importlib.machinery.ModuleSpec(fullname, self, is_package=len(parts) == 1)

    def create_module(self, spec: importlib.machinery.ModuleSpec) -> types.ModuleType:
        parts = spec.name.split(".")
        if len(parts) == 1:
            module = types.ModuleType(spec.name)
            module.__path__ = []  # a package: its msg/srv come from this finder
            return module
        return _module(parts[0], parts[1])

    def exec_module(self, module: types.ModuleType) -> None:
        return None


_FINDER = _Finder()


def install(package_roots: Iterable[Path]) -> None:
    """Serve every package folder (its name is the package) from its definitions."""
    for root in package_roots:
        _ROOTS[root.name.replace("-", "_")] = root
    if _FINDER not in sys.meta_path:
        sys.meta_path.insert(0, _FINDER)
