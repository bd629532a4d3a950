"""Config files: YAML read with OmegaConf over the schema, ``base:`` files first, then
``key=value`` overrides; every problem one line (`ConfigError`)."""

from __future__ import annotations

from pathlib import Path

from omegaconf import DictConfig, OmegaConf
from omegaconf.errors import OmegaConfBaseException

from navjax.config.checks import validate
from navjax.config.schema import Config, ConfigError


def _one_line(err: Exception) -> str:
    msg = str(err).strip().splitlines()
    head = msg[0] if msg else type(err).__name__
    key = getattr(err, "full_key", None)
    return f"{key}: {head}" if key and key not in head else head


def _yaml(path: Path):
    """A config file's YAML as OmegaConf reads it; ConfigError, one line, for a file
    that cannot be read, is not YAML (or uses a tag such as ``!!python/object``) or does
    not hold a mapping."""
    import yaml

    where = f"config file {str(path)!r}"
    try:
        data = OmegaConf.load(path)
    except (OSError, UnicodeDecodeError) as err:
        raise ConfigError(f"{where} cannot be read ({type(err).__name__}: {err})") from None
    except yaml.YAMLError as err:
        mark = getattr(err, "problem_mark", None)
        at = f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        problem = getattr(err, "problem", None) or type(err).__name__
        raise ConfigError(f"{where} is not valid YAML{at}: {problem}") from None
    if not isinstance(data, DictConfig):
        raise ConfigError(f"{where} must hold a mapping of keys (such as train: ...)")
    return data


def _read(path: Path, seen: tuple[Path, ...] = ()):
    """A YAML file's values over those of the file its ``base`` key names (a path
    relative to it), recursively."""
    if path.is_dir():
        raise ConfigError(f"config file {str(path)!r} is a directory")
    if not path.is_file():
        raise ConfigError(f"config file {str(path)!r} does not exist")
    if path.resolve() in seen:
        raise ConfigError(f"config file {str(path)!r}: its base files form a cycle")
    data = _yaml(path)
    base = data.pop("base", None)
    if base is None:
        return data
    if not isinstance(base, str):
        raise ConfigError(f"config file {str(path)!r}: base={base!r} must be a file name")
    parent = _read(path.parent / base, (*seen, path.resolve()))
    return OmegaConf.merge(parent, data)


def load(path: str | Path | None = None, overrides: list[str] | tuple[str, ...] = ()) -> Config:
    """The config of a YAML file (or the defaults) with ``key=value`` overrides applied.
    A file may start from another: ``base: ours.yaml`` (relative to it) takes that
    file's values, and the file's own replace them.

    Raises ConfigError, naming the key, for an unknown key, a wrong type, or a bad value.
    """
    schema = OmegaConf.structured(Config)
    try:
        merged = schema
        if path is not None:
            merged = OmegaConf.merge(merged, _read(Path(path)))
        bad = [o for o in overrides if "=" not in o]
        if bad:
            raise ConfigError(f"override {bad[0]!r} is not of the form key=value")
        if overrides:
            merged = OmegaConf.merge(merged, OmegaConf.from_dotlist(list(overrides)))
        cfg = OmegaConf.to_object(merged)
    except OmegaConfBaseException as err:
        raise ConfigError(_one_line(err)) from None
    except TypeError as err:  # e.g. a dotted override into a list
        raise ConfigError(f"{_one_line(err)} (a list, such as env.mix, is set whole)") from None
    validate(cfg)
    return cfg


def to_yaml(cfg: Config) -> str:
    return OmegaConf.to_yaml(OmegaConf.structured(cfg))


def from_dict(data: dict) -> Config:
    try:
        cfg = OmegaConf.to_object(OmegaConf.merge(OmegaConf.structured(Config), data))
    except OmegaConfBaseException as err:
        raise ConfigError(_one_line(err)) from None
    validate(cfg)
    return cfg
