"""Why a run stopped: the first value that was not finite, and the key behind a failure at t = 0.

A run that fails is cut at its first NaN or infinite value; one that fails
at its start is diagnosed by evaluating the loop once at t = 0 and naming the
scenario key most likely responsible (:func:`_start_culprit`).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from ..blocks.adapter import settle_static
from ..blocks.block import SimulationError, initial_state, pinned_mode_time
from ..loops import build_loop
from ..scenario.spec import Scenario
from .piecewise import _segments, switch_times_of


def _first_nonfinite(signals: dict, states: dict) -> tuple[int, str] | None:
    """``(index, name)`` of the first NaN or infinite value of a run, or None."""
    first = None
    for name, values in (*signals.items(), *states.items()):
        bad = np.flatnonzero(~np.isfinite(values))
        if bad.size and (first is None or bad[0] < first[0]):
            first = (int(bad[0]), name)
    return first


def _refuse_nonfinite(t, signals, states) -> None:
    found = _first_nonfinite(signals, states)
    if found is not None:
        k, name = found
        err = SimulationError(f"{name} became NaN or infinite at t = {t[k]:.4f} s (an overflow)")
        err.partial = (t, signals, states)
        raise err


def _finite_part(t, signals, states):
    """A failed run's partial signals, up to the first NaN or infinite value."""
    found = _first_nonfinite(signals, states)
    if found is None:
        return t, signals, states
    k = found[0]
    return t[:k], {n: v[:k] for n, v in signals.items()}, {n: v[:k] for n, v in states.items()}


#: Blocks of the scenario's loops, and the sections whose values they take.
_BLOCK_SECTIONS = {
    "reference": ("reference", "camera"),
    "camera": ("camera",),
    "identifier": ("identifier",),
    "controller": ("controller",),
    "joint_pd": ("robot",),
    "arm": ("arm", "robot"),
}

#: Values beyond this at t = 0 count as an overflow to come.
_HUGE = 1e150


def _start_culprit(scenario: Scenario) -> str | None:
    """Why a run fails at its start: the block whose values are not finite there, and the key.

    The loop is evaluated at t = 0 and its initial state; a block that starts
    from a huge state (beyond 1e150), or that is fed inputs below that but
    puts out, or changes at, NaN, infinite or huge values, is a source.  Of
    the sections whose values the sources take, the value furthest from its
    default (in orders of magnitude) is named.  None if every value at t = 0
    is finite.
    """
    try:
        loop = build_loop(scenario)
        sources = _start_sources(loop, scenario.simulation.time)
    except Exception:  # noqa: BLE001 - a diagnosis must not hide the failure it explains
        return None
    if not sources:
        return None
    sections = [sec for name, _ in sources for sec in _BLOCK_SECTIONS.get(name, ())]
    extreme = _most_extreme(scenario, sections) or _most_extreme(scenario, _BLOCK_SECTIONS)
    where = "; ".join(f"the {name} block's {what}" for name, what in sources)
    if extreme is None:
        return f"{loop.name}: at t = 0, {where}"
    key, value = extreme
    return f"{key}: at t = 0, {where}, with {key} = {value:.3g}"


def _start_sources(loop, time) -> list[tuple[str, str]]:
    """``(block name, what is not finite)`` of each block that fails at t = 0 on finite inputs."""
    x = initial_state(loop)
    first = _segments(time[:2], switch_times_of(loop))[0][0]
    found = []
    with pinned_mode_time(0.5 * (first[0] + first[-1])), np.errstate(all="ignore"):
        blocks = settle_static(loop, float(time[0]), x, skip=_huge)
        for block in blocks:
            sys, what = block.system, []
            mask = ~(np.abs(block.state) <= _HUGE)
            if mask.any():
                names = [sys.state_labels[i] for i in np.flatnonzero(mask)]
                what.append(f"initial {_are(names)} {_show(block.state, mask)}")
            if block.output is not None:  # not fed by a source
                mask = ~(np.abs(block.output) <= _HUGE)
                names = [sys.output_labels[i] for i in np.flatnonzero(mask)]
                if names:
                    what.append(f"output {_are(names)} {_show(block.output, mask)}")
                if isinstance(block.rate, SimulationError):
                    what.append(f"check fails ({block.rate})")
                elif block.rate is not None:
                    mask = ~(np.abs(block.rate) <= _HUGE)
                    names = [sys.state_labels[i] for i in np.flatnonzero(mask)]
                    if names:
                        what.append(f"rate of {_are(names)} {_show(block.rate, mask)}")
            if what:
                found.append((sys.name, " and ".join(what)))
    return found


def _huge(values: np.ndarray) -> bool:
    """Whether any of ``values`` is beyond :data:`_HUGE`, or NaN."""
    return not np.all(np.abs(values) <= _HUGE)


def _are(names: list[str]) -> str:
    return f"{names[0]} is" if len(names) == 1 else f"{', '.join(names)} are"


def _show(values: np.ndarray, mask: np.ndarray) -> str:
    shown = sorted({f"{v:.3g}" for v in values[mask]})
    return "/".join(shown)


def _most_extreme(scenario: Scenario, sections) -> tuple[str, float] | None:
    """The value of ``sections`` furthest from the default scenario's, in orders of magnitude."""
    default = Scenario()
    best = None
    for section in dict.fromkeys(sections):
        ours, theirs = getattr(scenario, section), getattr(default, section)
        for f in dataclasses.fields(ours):
            value, ref = getattr(ours, f.name), getattr(theirs, f.name)
            values = value if isinstance(value, tuple) else (value,)
            refs = ref if isinstance(ref, tuple) else (ref,)
            for i, v in enumerate(values):
                if isinstance(v, bool) or not isinstance(v, (int, float)):
                    continue
                r = refs[i] if i < len(refs) and isinstance(refs[i], (int, float)) else 1.0
                if v == r:
                    continue
                score = abs(math.log10(max(abs(v), 1e-300)) - math.log10(max(abs(r), 1.0)))
                key = f"{section}.{f.name}" + (f"[{i}]" if isinstance(value, tuple) else "")
                if best is None or score > best[0]:
                    best = (score, key, float(v))
    return None if best is None else best[1:]
