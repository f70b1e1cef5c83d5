"""A run's configuration: TOML-shaped data into frozen dataclasses, validated, with errors that name the key.

``from_toml(text)`` / ``from_dict(d)`` build a ``Config``; ``apply(cfg, {"a.b": v})``
sets dotted keys (``--set KEY=VALUE``, ``parse_assignment``); ``to_toml(cfg)`` writes the
full config back as TOML that loads unchanged. Every section is a dataclass owned by the
module that uses it; this module only composes them and converts types. Unknown keys,
wrong types, wrong lengths and out-of-range values raise ``ConfigError("section.key: why")``.
Pure: reading a config file, and the files it names, is ``common.runtime.configfile``'s.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import tomllib
import typing
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, Literal

from common.checks import positive
from common.control.controller import ControllerParams, controller
from common.control.dob import DobParams
from common.control.fuzzy import AdaptiveParams
from common.control.impedance import ImpedanceParams
from common.control.pid import PidParams
from common.coupling.base import CouplingParams
from common.coupling.scenario import PathParams
from common.model.plant import DisturbanceParams
from common.net.link import LinkParams
from common.side.step import SideParams


class ConfigError(ValueError):
    """A configuration problem; the message starts with the dotted key."""


@dataclass(frozen=True)
class SimParams:
    """Loop rate and run length: dt [s], duration [s]; divergence bounds."""

    dt: float = 0.001
    duration: float = 20.0
    plant_substeps: int = 1
    max_joint_speed: float = 50.0  # rad/s: beyond it the run is declared diverged
    max_task_error: float = 2.0  # m: |x - x_d| beyond it the run is declared diverged

    def __post_init__(self) -> None:
        if not 1e-5 <= self.dt <= 0.1:
            raise ValueError(f"dt: must be in [1e-5, 0.1] s, got {self.dt!r}")
        if not self.duration > 0.0:
            raise ValueError(f"duration: must be > 0 s, got {self.duration!r}")
        if self.plant_substeps < 1:
            raise ValueError(f"plant_substeps: must be >= 1, got {self.plant_substeps!r}")
        positive(self, "max_joint_speed", "max_task_error")


@dataclass(frozen=True)
class ChannelParams:
    """Both directions of the channel: master-to-slave and slave-to-master."""

    m2s: LinkParams = field(default_factory=LinkParams)
    s2m: LinkParams = field(default_factory=LinkParams)


def _slave_default() -> SideParams:
    return SideParams(disturbance=DisturbanceParams(constant=(1.0, 1.0)))


@dataclass(frozen=True)
class Config:
    """The whole run. Defaults are the paper's where it prints them (``docs/model.md`` says
    where it does not, and what is used instead)."""

    sim: SimParams = field(default_factory=SimParams)
    path: PathParams = field(default_factory=PathParams)
    coupling: CouplingParams = field(default_factory=CouplingParams)
    impedance: ImpedanceParams = field(default_factory=ImpedanceParams)
    anfis: AdaptiveParams = field(default_factory=AdaptiveParams)
    rbf: AdaptiveParams = field(default_factory=AdaptiveParams)
    dob: DobParams = field(default_factory=DobParams)
    pid: PidParams = field(default_factory=PidParams)
    master: SideParams = field(default_factory=SideParams)
    slave: SideParams = field(default_factory=_slave_default)
    channel: ChannelParams = field(default_factory=ChannelParams)

    def controller_params(self, name: str) -> ControllerParams:
        """The parameters of controller ``name``: the impedance and the sections of its compensators."""
        c = controller(name)
        return ControllerParams(self.impedance, getattr(self, c.network) if c.network else None,
                                self.dob if c.dob else None, self.pid if c.pid else None)  # fmt: skip


# ---------------------------------------------------------------- loading


def _convert(tp: Any, value: Any, key: str, default: Any) -> Any:
    origin = typing.get_origin(tp)
    if dataclasses.is_dataclass(tp):
        if not isinstance(value, dict):
            raise ConfigError(f"{key}: expected a table, got {type(value).__name__}")
        return build(tp, value, key, default)
    if origin is Literal:
        options = typing.get_args(tp)
        if value not in options:
            raise ConfigError(f"{key}: must be one of {', '.join(map(repr, options))}, got {value!r}")
        return value
    if origin is tuple:
        args = typing.get_args(tp)
        if not isinstance(value, list | tuple):
            raise ConfigError(f"{key}: expected a list of {len(args)} numbers, got {value!r}")
        if len(value) != len(args):
            raise ConfigError(f"{key}: expected {len(args)} values, got {len(value)}")
        return tuple(_convert(a, v, f"{key}[{i}]", None) for i, (a, v) in enumerate(zip(args, value)))
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{key}: expected true or false, got {value!r}")
        return value
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{key}: expected an integer, got {value!r}")
        return value
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ConfigError(f"{key}: expected a number, got {value!r}")
        try:
            v = float(value)
        except OverflowError:
            raise ConfigError(f"{key}: number too large, got {value!r}") from None
        if not math.isfinite(v):
            raise ConfigError(f"{key}: must be finite, got {value!r}")
        return v
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(f"{key}: expected a string, got {value!r}")
        return value
    raise ConfigError(f"{key}: unsupported type {tp!r}")  # a bug in a dataclass, not in the file


@functools.cache
def _fields(cls: type) -> tuple[dict[str, Any], list[str]]:
    """Type hints and field names of a config dataclass (resolving hints is slow: ~0.1 ms)."""
    return typing.get_type_hints(cls), [f.name for f in dataclasses.fields(cls)]


def build(cls: type, data: dict[str, Any], prefix: str, default: Any = None) -> Any:
    """The config dataclass ``cls`` from the TOML-shaped table ``data`` on top of ``default``
    (or ``cls()``), validated; errors name the key under ``prefix``."""
    hints, names = _fields(cls)
    for k in data:
        if k not in names:
            where = f"{prefix}.{k}" if prefix else k
            raise ConfigError(f"{where}: unknown key (known here: {', '.join(names)})")
    base = default if default is not None else cls()
    kwargs = {}
    for name in names:
        key = f"{prefix}.{name}" if prefix else name
        current = getattr(base, name)
        if name in data:
            kwargs[name] = _convert(hints[name], data[name], key, current)
        else:
            kwargs[name] = current
    try:
        return cls(**kwargs)
    except ValueError as err:
        if isinstance(err, ConfigError):
            raise
        raise ConfigError(f"{prefix}.{err}" if prefix else str(err)) from None


def from_dict(data: dict[str, Any]) -> Config:
    """Build and validate a Config from nested dicts (missing keys take defaults)."""
    return build(Config, data, "")


def update_link(current: LinkParams, changes: dict[str, Any], prefix: str) -> LinkParams:
    """``current`` with ``changes`` (nested dicts, TOML-shaped) applied and validated.

    Used to change a channel direction while it runs; errors name the key
    under ``prefix`` (e.g. ``channel.m2s``) like a config file's would.
    """
    return build(LinkParams, changes, prefix, current)


def from_toml(text: str, source: str = "<config>") -> Config:
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise ConfigError(f"{source}: not valid TOML: {err}") from None
    return from_dict(data)


# ---------------------------------------------------------------- dotted keys


def set_key(data: dict[str, Any], dotted: str, value: Any) -> None:
    """Set ``a.b.c`` in nested dicts (TOML-shaped); raises ConfigError for an unknown key."""
    parts = dotted.split(".")
    node = data
    for i, p in enumerate(parts[:-1]):
        if not isinstance(node.get(p), dict):
            raise ConfigError(f"{'.'.join(parts[: i + 1])}: not a table of the config (setting {dotted})")
        node = node[p]
    if parts[-1] not in node:
        known = ", ".join(k for k in node if not isinstance(node[k], dict))
        raise ConfigError(f"{dotted}: unknown config key (known here: {known})")
    node[parts[-1]] = value


def apply(cfg: Config, assignment: dict[str, Any]) -> Config:
    """``cfg`` with dotted keys set, validated like a config file (ConfigError names the key)."""
    if not assignment:
        return cfg
    data = to_dict(cfg)
    for key, v in assignment.items():
        set_key(data, key, v)
    return from_dict(data)


def parse_value(text: str, what: str) -> Any:
    """One value as a command line gives it: an integer, a number, ``true``/``false``, a TOML
    array in brackets (``[200, 200]``, for a key of two values), a quoted TOML string (for one
    with a comma in it) or a bare word (a string)."""
    item = text.strip()
    if not item:
        raise ValueError(f"{what}: empty value")
    if item[0] in "\"'":
        try:
            return tomllib.loads(f"v = {item}")["v"]
        except tomllib.TOMLDecodeError as err:
            raise ValueError(f"{what}: not a TOML string: {item!r} ({err})") from None
    if item.startswith("["):
        try:
            v = tomllib.loads(f"v = {item}")["v"]
        except tomllib.TOMLDecodeError as err:
            raise ValueError(f"{what}: not a TOML array: {item!r} ({err})") from None
        return tuple(v)  # hashable: a sweep's cells are keyed on their values
    if item in ("true", "false"):
        return item == "true"
    try:
        return int(item) if item.lstrip("-").isdigit() else float(item)
    except ValueError:
        return item


def split_values(spec: str) -> list[str]:
    """The comma-separated items of ``spec``, a comma inside brackets or quotes not splitting."""
    items, depth, start, quote = [], 0, 0, ""
    for i, ch in enumerate(spec):
        if quote:
            quote = "" if ch == quote else quote
            continue
        if ch in "\"'":
            quote = ch
        depth += {"[": 1, "]": -1}.get(ch, 0)
        if ch == "," and depth == 0:
            items.append(spec[start:i])
            start = i + 1
    items.append(spec[start:])
    return items


def parse_assignment(item: str) -> tuple[str, Any]:
    """``KEY=VALUE`` (``--set``) into the dotted key and its one value (``parse_value``); a list
    of values or an ``a:b:n`` range is a sweep's (``teleop sweep --set``), refused here."""
    key, sep, text = item.partition("=")
    key = key.strip()
    if not sep or not key:
        raise ValueError(f"--set {item!r}: expected KEY=VALUE")
    what = f"--set {key}"
    if len(split_values(text)) > 1 or (text.count(":") == 2 and text.strip()[:1] not in "\"'"):
        raise ValueError(f"{what}: one value expected, got {text!r} (a list or a:b:n range of values is a "
                         f"sweep: teleop sweep --set {key}={text})")  # fmt: skip
    return key, parse_value(text, what)


def assignments(items: Sequence[str]) -> dict[str, Any]:
    """``--set``'s items (``parse_assignment`` each) as one assignment; a key given twice is refused."""
    out: dict[str, Any] = {}
    for item in items:
        key, value = parse_assignment(item)
        if key in out:
            raise ValueError(f"--set {key}: given twice")
        out[key] = value
    return out


# ---------------------------------------------------------------- dumping


def to_dict(cfg: Any) -> dict[str, Any]:
    """Nested plain dicts (tuples as lists), JSON- and TOML-ready."""

    def conv(v: Any) -> Any:
        if dataclasses.is_dataclass(v):
            return {f.name: conv(getattr(v, f.name)) for f in dataclasses.fields(v)}
        if isinstance(v, tuple):
            return [conv(x) for x in v]
        return v

    return conv(cfg)


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return repr(v)  # repr round-trips exactly and is valid TOML for finite floats
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    raise TypeError(f"cannot write {v!r} as TOML")


def to_toml(cfg: Config) -> str:
    """The full config as TOML; ``from_toml(to_toml(c)) == c``."""
    lines: list[str] = []

    def table(name: str, d: dict[str, Any]) -> None:
        scalars = {k: v for k, v in d.items() if not isinstance(v, dict)}
        if name:
            lines.append(f"\n[{name}]")
        lines.extend(f"{k} = {_toml_value(v)}" for k, v in scalars.items())
        for k, v in d.items():
            if isinstance(v, dict):
                table(f"{name}.{k}" if name else k, v)

    table("", to_dict(cfg))
    return "\n".join(lines).lstrip("\n") + "\n"
