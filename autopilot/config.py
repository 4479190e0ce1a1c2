"""Configuration: YAML files under ``config/``, validated key by key.

The repository's ``config/`` folder ships inside the package as ``autopilot._bundled_config``
(pyproject maps that package name onto the folder); an installed wheel finds it with
``importlib.resources``, a source checkout (editable install) reads its own ``config/``. A folder
named by $UUV_AUTOPILOT_CONFIG replaces the bundled one. :func:`config_file` is the one answer
to "where is config file X"; every reader goes through it.

Every error names the file, the key (dotted path) and what was expected, so that a user can fix
the file without reading the code. Validation is strict: unknown keys are errors, not ignored.
"""

from __future__ import annotations

import copy
import functools
import importlib.resources
import math
import os
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

import yaml

CONFIG_DIR_ENV = "UUV_AUTOPILOT_CONFIG"
BUNDLED_CONFIG_PACKAGE = "autopilot._bundled_config"
"""The package that holds the bundled YAML: the repository's ``config/`` (see pyproject.toml)."""


class ConfigError(ValueError):
    """A configuration value is missing, unknown or invalid. The message names file and key."""

    def __init__(self, source: str, key: str, problem: str) -> None:
        self.source = source
        self.key = key
        self.problem = problem
        super().__init__(f"{source}: {key}: {problem}")


@functools.lru_cache(maxsize=1)
def bundled_config_dir() -> Path:
    """The folder of the YAML shipped with the package: ``autopilot/_bundled_config`` of an
    installed wheel, found with ``importlib.resources``; in a source checkout (an editable
    install, or ``PYTHONPATH`` set to a clone) the checkout's own ``config/``, so code and
    config always come from the same tree."""
    checkout = Path(__file__).resolve().parent.parent
    if (checkout / "pyproject.toml").is_file() and (checkout / "config" / "service.yaml").is_file():
        return checkout / "config"
    try:
        root = importlib.resources.files(BUNDLED_CONFIG_PACKAGE)
    except ModuleNotFoundError:
        raise ConfigError(BUNDLED_CONFIG_PACKAGE, "<package>",
                          "the bundled configuration is not installed; reinstall uuv-autopilot "
                          f"or set {CONFIG_DIR_ENV}") from None
    if not isinstance(root, Path):  # e.g. imported from a zip archive
        raise ConfigError(BUNDLED_CONFIG_PACKAGE, "<package>",
                          f"the bundled configuration is not a folder on disk ({root!r}); "
                          f"set {CONFIG_DIR_ENV}")
    return root


def config_dir() -> Path:
    """The folder the config files are read from: $UUV_AUTOPILOT_CONFIG when set, otherwise
    the bundled YAML (:func:`bundled_config_dir`)."""
    env = os.environ.get(CONFIG_DIR_ENV)
    if env:
        return Path(env)
    return bundled_config_dir()


def config_file(*parts: str | os.PathLike[str]) -> Path:
    """Where config file ``parts`` is (``config_file("vehicles", "bluerov2.yaml")``): inside
    $UUV_AUTOPILOT_CONFIG when set, otherwise inside the bundled YAML. The path may not exist;
    reading it with :func:`load_yaml` then raises a ConfigError naming it."""
    return config_dir().joinpath(*parts)


def config_names(folder: str) -> list[str]:
    """The names (file stems) of the ``*.yaml`` files in config folder ``folder``
    (``"vehicles"``, ``"paths"``), sorted."""
    return sorted(p.stem for p in config_file(folder).glob("*.yaml"))


class _UniqueKeyLoader(yaml.SafeLoader):
    """PyYAML's safe loader, except that a key given twice in one mapping is an error (PyYAML
    keeps the last silently, so a misspelt override would hide the first value)."""

    def construct_mapping(self, node: yaml.MappingNode, deep: bool = False) -> dict[Any, Any]:
        seen: dict[Any, yaml.Node] = {}
        for key_node, _ in node.value:
            key = self.construct_object(key_node, deep=deep)
            if key in seen:
                raise yaml.constructor.ConstructorError(
                    "while constructing a mapping", node.start_mark,
                    f"found duplicate key {key!r} (first at line {seen[key].start_mark.line + 1})",
                    key_node.start_mark)
            seen[key] = key_node
        return super().construct_mapping(node, deep=deep)


@functools.lru_cache(maxsize=64)
def _parsed(text: str) -> Any:
    """The YAML document ``text`` parsed (a SafeLoader: no arbitrary objects), kept for the next
    read of the same text. Callers get a copy (``load_yaml``): the cached value is never handed out."""
    return yaml.load(text, Loader=_UniqueKeyLoader)


def load_yaml(path: str | os.PathLike[str]) -> dict[str, Any]:
    """Read one YAML mapping; a missing file, bad YAML or a non-mapping raises ConfigError.

    The file is read every time; its parse is cached by its text (a study builds a controller
    per run from the same gains file), so an edited file is always parsed anew. The mapping
    returned is the caller's own (a deep copy of the cached parse)."""
    p = Path(path)
    try:
        text = p.read_text()
    except OSError as exc:
        raise ConfigError(str(p), "<file>", f"cannot read: {exc.strerror or exc}") from exc
    try:
        data = copy.deepcopy(_parsed(text))
    except yaml.YAMLError as exc:
        raise ConfigError(str(p), "<file>", f"invalid YAML: {exc}") from exc
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise ConfigError(str(p), "<root>", f"expected a mapping, got {type(data).__name__}")
    return data


class Section:
    """A view of one mapping of a config file that validates as it is read.

    ``take_*`` pops a key with a type check and a default; ``done()`` then rejects any key that
    was not taken, so a misspelt key is an error rather than a silently ignored setting.
    """

    def __init__(self, data: Mapping[str, Any] | None, source: str, prefix: str = "") -> None:
        if data is not None and not isinstance(data, Mapping):
            raise ConfigError(source, prefix or "<root>", f"expected a mapping, got {type(data).__name__}")
        self._data = dict(data or {})
        self.source = source
        self.prefix = prefix

    def key(self, name: str) -> str:
        return f"{self.prefix}.{name}" if self.prefix else name

    def error(self, name: str, problem: str) -> ConfigError:
        return ConfigError(self.source, self.key(name), problem)

    def has(self, name: str) -> bool:
        return name in self._data

    def keys(self) -> list[str]:
        return list(self._data)

    _MISSING = object()

    def _pop(self, name: str, default: Any) -> Any:
        if name in self._data:
            return self._data.pop(name)
        if default is Section._MISSING:
            raise self.error(name, "required key is missing")
        return default

    def take_float(
        self, name: str, default: Any = _MISSING, *, min: float | None = None,
        max: float | None = None, positive: bool = False,
    ) -> float:
        v = self._pop(name, default)
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise self.error(name, f"expected a number, got {v!r}")
        v = float(v)
        if not math.isfinite(v):
            raise self.error(name, f"expected a finite number, got {v!r}")
        if positive and v <= 0:
            raise self.error(name, f"expected a number > 0, got {v!r}")
        if min is not None and v < min:
            raise self.error(name, f"expected a number >= {min}, got {v!r}")
        if max is not None and v > max:
            raise self.error(name, f"expected a number <= {max}, got {v!r}")
        return v

    def take_int(self, name: str, default: Any = _MISSING, *, min: int | None = None,
                 max: int | None = None) -> int:
        v = self._pop(name, default)
        if isinstance(v, bool) or not isinstance(v, int):
            raise self.error(name, f"expected an integer, got {v!r}")
        if (min is not None and v < min) or (max is not None and v > max):
            raise self.error(name, f"expected an integer in [{min}, {max}], got {v!r}")
        return v

    def take_bool(self, name: str, default: Any = _MISSING) -> bool:
        v = self._pop(name, default)
        if not isinstance(v, bool):
            raise self.error(name, f"expected true or false, got {v!r}")
        return v

    def take_str(self, name: str, default: Any = _MISSING, *,
                 choices: Iterable[str] | None = None) -> str:
        v = self._pop(name, default)
        if not isinstance(v, str):
            raise self.error(name, f"expected a string, got {v!r}")
        if choices is not None:
            options = list(choices)
            if v not in options:
                raise self.error(name, f"expected one of {', '.join(options)}; got {v!r}")
        return v

    def take_vector(self, name: str, default: Any = _MISSING, *, length: int | None = None,
                    nonnegative: bool = False, positive: bool = False) -> tuple[float, ...]:
        """A list of finite numbers; a scalar is broadcast when ``length`` is given."""
        v = self._pop(name, default)
        if isinstance(v, (int, float)) and not isinstance(v, bool) and length is not None:
            v = [v] * length
        if not isinstance(v, (list, tuple)):
            raise self.error(name, f"expected a list of numbers, got {v!r}")
        out: list[float] = []
        for i, x in enumerate(v):
            if isinstance(x, bool) or not isinstance(x, (int, float)) or not math.isfinite(x):
                raise self.error(f"{name}[{i}]", f"expected a finite number, got {x!r}")
            if positive and x <= 0:
                raise self.error(f"{name}[{i}]", f"expected a number > 0, got {x!r}")
            if nonnegative and x < 0:
                raise self.error(f"{name}[{i}]", f"expected a number >= 0, got {x!r}")
            out.append(float(x))
        if length is not None and len(out) != length:
            raise self.error(name, f"expected {length} numbers, got {len(out)}")
        return tuple(out)

    def take_section(self, name: str, default: Any = _MISSING) -> Section:
        v = self._pop(name, {} if default is Section._MISSING else default)
        if v is None:
            v = {}
        return Section(v, self.source, self.key(name))

    def take_list(self, name: str, default: Any = _MISSING) -> list[Any]:
        v = self._pop(name, default)
        if not isinstance(v, list):
            raise self.error(name, f"expected a list, got {v!r}")
        return v

    def take_raw(self, name: str, default: Any = _MISSING) -> Any:
        return self._pop(name, default)

    def done(self) -> None:
        """Raise for the first key that nothing read: unknown keys are never silently ignored."""
        if self._data:
            name = sorted(self._data)[0]
            raise self.error(name, "unknown key")
