"""The one schema for config/: each TOML file is one section of :class:`Config`.

``load_config(dir)`` reads every file, validates it against its section's model and reports every
problem at once, each naming the file and the key, e.g.::

    config/machine.toml: links[1].max_deg = 95.0: Input should be less than or equal to 90

The section models live beside the cores that use them (``daemon/kinematics/settings.py`` …); this
module only composes them and knows which file holds which section.
"""

from __future__ import annotations

import os
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from pydantic import ValidationError

from daemon.control.settings import ControlConfig
from daemon.kinematics.settings import MachineConfig
from daemon.perception.settings import PerceptionConfig
from daemon.planning.settings import SprayConfig
from daemon.schema import StrictModel
from daemon.service.settings import DaemonConfig
from drivers.sim.settings import SimConfig

REPO_CONFIG = Path(__file__).resolve().parent.parent / "config"
SYSTEM_CONFIG = Path("/etc/shotcrete")

# section name -> (file name, model, required)
SECTIONS: dict[str, tuple[str, type[StrictModel], bool]] = {
    "machine": ("machine.toml", MachineConfig, True),
    "perception": ("perception.toml", PerceptionConfig, False),
    "spray": ("spray.toml", SprayConfig, False),
    "control": ("control.toml", ControlConfig, False),
    "sim": ("sim.toml", SimConfig, False),
    "daemon": ("daemon.toml", DaemonConfig, False),
}


class ConfigError(Exception):
    """A config directory that cannot be used; ``problems`` holds one line per fault."""

    def __init__(self, problems: list[str]):
        self.problems = problems
        super().__init__("\n".join(problems))


@dataclass(frozen=True)
class Config:
    """Every section, validated, plus the directory it came from (for relative file paths)."""

    directory: Path
    machine: MachineConfig
    perception: PerceptionConfig
    spray: SprayConfig
    control: ControlConfig
    sim: SimConfig
    daemon: DaemonConfig

    def resolve(self, path: str | Path) -> Path:
        """A path named in a config file, relative to the config directory."""
        p = Path(path)
        return p if p.is_absolute() else (self.directory / p)


def default_config_dir() -> Path:
    """``$SHOTCRETE_CONFIG``, else the repository's config/, else /etc/shotcrete."""
    env = os.environ.get("SHOTCRETE_CONFIG")
    if env:
        return Path(env)
    if (REPO_CONFIG / "machine.toml").is_file():
        return REPO_CONFIG
    return SYSTEM_CONFIG


def _key(loc: tuple[Any, ...]) -> str:
    out = ""
    for part in loc:
        if isinstance(part, int):
            out += f"[{part}]"
        else:
            out += f".{part}" if out else str(part)
    return out or "(top level)"


def format_validation_error(label: str, err: ValidationError) -> list[str]:
    """One line per pydantic error: ``file: key = value: what is wrong``."""
    lines = []
    for e in err.errors(include_url=False):
        key = _key(tuple(e["loc"]))
        if e["type"] == "extra_forbidden":
            lines.append(f"{label}: {key}: unknown key (misspelt, or not valid here)")
            continue
        msg = e["msg"].removeprefix("Value error, ")
        value = e.get("input")
        shown = "" if isinstance(value, dict | list) or value is None else f" = {value!r}"
        lines.append(f"{label}: {key}{shown}: {msg}")
    return lines


def _label(directory: Path, filename: str) -> str:
    try:
        return str((directory / filename).relative_to(Path.cwd()))
    except ValueError:
        return str(directory / filename)


def read_toml(path: Path, label: str) -> dict[str, Any]:
    """A TOML file as a dict, or a ConfigError naming the file and line."""
    try:
        with path.open("rb") as fh:
            return tomllib.load(fh)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError([f"{label}: not valid TOML: {exc}"]) from None
    except UnicodeDecodeError as exc:
        raise ConfigError([f"{label}: not UTF-8 text: {exc}"]) from None
    except OSError as exc:
        raise ConfigError([f"{label}: cannot read: {exc.strerror}"]) from None


def load_config(directory: str | Path | None = None) -> Config:
    """Load and validate a config directory; raises ConfigError listing every problem."""
    d = Path(directory) if directory is not None else default_config_dir()
    if not d.is_dir():
        raise ConfigError([f"{d}: config directory does not exist (give --config DIR)"])
    problems: list[str] = []
    sections: dict[str, StrictModel] = {}
    for section, (filename, model, required) in SECTIONS.items():
        path = d / filename
        label = _label(d, filename)
        if not path.is_file():
            if required:
                problems.append(f"{label}: missing (this file is required)")
                continue
            data: dict[str, Any] = {}
        else:
            try:
                data = read_toml(path, label)
            except ConfigError as exc:
                problems.extend(exc.problems)
                continue
        try:
            sections[section] = model.model_validate(data)
        except ValidationError as exc:
            problems.extend(format_validation_error(label, exc))
    known = {f for f, _, _ in SECTIONS.values()}
    for extra in sorted(p.name for p in d.glob("*.toml") if p.name not in known):
        problems.append(f"{_label(d, extra)}: not a known config file (known: {', '.join(sorted(known))})")
    if not problems:
        problems = _cross_checks(d, sections)
    if problems:
        raise ConfigError(problems)
    return Config(directory=d.resolve(), **sections)  # type: ignore[arg-type]


def _cross_checks(d: Path, sections: dict[str, StrictModel]) -> list[str]:
    """Values one file holds that must fit another's: the scan job's poses, the boom's joints."""
    from daemon.kinematics.chain import Chain

    chain = Chain.from_config(sections["machine"])  # type: ignore[arg-type]
    label = _label(d, "daemon.toml")
    problems = []
    for k, pose in enumerate(sections["daemon"].jobs.scan_poses):  # type: ignore[attr-defined]
        where = f"{label}: [jobs] scan_poses[{k}]"
        if len(pose) != chain.n:
            problems.append(f"{where}: needs {chain.n} joint values ({', '.join(chain.names)}), got {len(pose)}")
            continue
        q = np.asarray(pose, dtype=float)
        for j in np.flatnonzero(~np.isfinite(q) | (q < chain.lower) | (q > chain.upper)):
            unit, scale = ("m", 1.0) if chain.prismatic[j] else ("°", 180.0 / np.pi)
            problems.append(f"{where}: {chain.names[j]} = {q[j] * scale:g} {unit} is outside its limits "
                            f"[{chain.lower[j] * scale:g}, {chain.upper[j] * scale:g}] {unit} (joints in rad / m)")
    return problems
