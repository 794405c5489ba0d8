"""What the commands share: their common options, checks of option values, the result folder.

A value of an option that a command refuses is a :class:`visctrl.UsageError`
naming the option (exit status 2, as argparse's own usage errors); a value that
the scenario refuses once an option put it there is said of the option too.
"""

from __future__ import annotations

import argparse
import math
import re
import warnings
from pathlib import Path

from ..errors import UsageError
from ..scenario import BACKENDS, Scenario, ScenarioError


def _folder(text: str) -> Path:
    # Path("") is the current folder: an empty --out is a mistake, not that.
    if not text:
        raise argparse.ArgumentTypeError("empty; give a folder")
    return Path(text)


def _scenario_argument(parser) -> None:
    parser.add_argument("scenario", type=Path, help="scenario TOML file (schema: docs/scenario.md)")


def _out_options(parser, default: Path | None = None) -> None:
    if default is None:
        parser.add_argument("--out", type=_folder, required=True, help="output folder (a new one)")
    else:
        parser.add_argument(
            "--out", type=_folder, default=default, help=f"output folder (default: {default})"
        )
    parser.add_argument(
        "--overwrite", action="store_true", help="replace an output folder that holds results"
    )
    parser.add_argument("--no-figures", action="store_true", help="skip the PNG figures")


def _backend_option(parser):
    parser.add_argument(
        "--backend",
        choices=BACKENDS,
        default=None,
        help="python-control's input_output_response on the interconnect or on the fused "
        "loop, or the compiled CasADi loop (default: the scenario's, 'control')",
    )


_RANGE = re.compile(r"^-[\d.]")


#: Options whose value is a range that may start with '-'.
_RANGE_OPTIONS = frozenset({"--theta", "--scale-range", "--depth-range"})


def _join_ranges(argv: list[str]) -> list[str]:
    # ``--theta -90:90:10`` (a space, as most type it): argparse would read the
    # range, which starts with '-', as an option.
    out, i = [], 0
    while i < len(argv):
        if argv[i] in _RANGE_OPTIONS and i + 1 < len(argv) and _RANGE.match(argv[i + 1]):
            out.append(f"{argv[i]}={argv[i + 1]}")
            i += 2
        else:
            out.append(argv[i])
            i += 1
    return out


def _result_folder(args, *, compiles: bool = True):
    """The command's result folder, kept on ``args`` for the exit status (:mod:`visctrl.cli.app`).

    A command that ``compiles`` (its loop through the C compiler) has the
    compile cache checked first, so that an unsafe one makes no folder.
    """
    from ..backends.jit import cache_dir, compiler
    from ..io.folders import ResultFolder

    if compiles and compiler() is not None:
        cache_dir()
    args.folder = ResultFolder(args.out, overwrite=args.overwrite)
    return args.folder


def _csv_list(text: str, option: str, convert=str) -> list:
    items = [item.strip() for item in text.split(",")]
    if not all(items):
        raise UsageError(f"{option}: expected a comma-separated list, got {text!r}")
    try:
        return [convert(item) for item in items]
    except ValueError:
        raise UsageError(f"{option}: expected comma-separated numbers, got {text!r}") from None


def _set_by_option(scenario: Scenario, option: str, key: str, value, unit: str = "") -> Scenario:
    """``scenario`` with ``key`` set to ``value``; what it says of the key is said of ``option``."""
    section, name = key.split(".")
    try:
        return scenario.replace(**{section: {name: value}})
    except ScenarioError as err:
        text = str(err).removeprefix(f"{key}: ")
        if "got " not in text:  # say what was given
            text = f"{value:g}{' ' + unit if unit else ''}: {text}"
        raise UsageError(f"{option}: {text}") from None


def _warn_hints(scenario: Scenario) -> None:
    """Warn of settings that run but mislead: the paper's identifier form on a noisy camera."""
    idn, cam = scenario.identifier, scenario.camera
    if idn.form == "paper" and cam.noise_px > 0:
        warnings.warn(
            f"identifier.form = 'paper' on a camera with noise_px = {cam.noise_px:g}: its "
            "estimate weighs the noise by t - t0 and goes far off once the arm slows "
            "(docs/estimators.md); form = 'least-squares' is the one for a noisy camera",
            stacklevel=2,
        )


def _only_with(args, needed: str, *options: str) -> None:
    """Refuse ``options`` given without ``needed``, which alone gives them a meaning."""
    if getattr(args, needed[2:].replace("-", "_")) is not None:
        return
    for option in options:
        if getattr(args, option[2:].replace("-", "_")) is not None:
            raise UsageError(f"{option}: applies only with {needed}")


def _finite_positive(option: str, value: float) -> float:
    """``value``, refused unless a finite number > 0."""
    if not (math.isfinite(value) and value > 0):
        raise UsageError(f"{option}: must be a finite number > 0, got {value}")
    return value


def _at_least(option: str, value: int, low: int) -> int:
    """``value``, refused below ``low``."""
    if value < low:
        raise UsageError(f"{option}: must be >= {low}, got {value}")
    return value
