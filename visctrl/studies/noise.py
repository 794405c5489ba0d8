"""The noise study: every estimator under pixel noise against the Cramér–Rao bound.

The bound is that of the linear model of the frames (``docs/estimators.md``,
"Noise study")::

    z_k = xi w_k + c + n_k

with ``w_k`` the task-space end point at frame ``k`` (the integrated
velocity), ``c`` unknown and ``n_k`` complex Gaussian with ``sigma`` per axis.
For regressors ``w_k`` that do not depend on the noise, any unbiased estimator
from the frames up to ``k`` has ``E|xi_hat - xi|^2 >= 2 sigma^2 / sum |w_j -
w_bar|^2`` (:func:`crlb`, relative to ``|xi|``).

:func:`noise_study` runs the sampled scenario's own loop once without noise
(the compiled back end) for the frames' true image points and velocities, and
then each estimator's discrete block (:func:`visctrl.loops.sampled_estimator`)
open loop on those points plus noise, for many noise seeds: one CasADi
frame step, rolled over the frames by ``mapaccum`` and mapped over the runs.
In a closed loop the estimate's noise would also move the arm, so the
regressors would depend on the noise: the study measures the estimators, not
the loop.
"""

from __future__ import annotations

import csv
import math
import numbers
import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import casadi as ca
import numpy as np

from ..backends import jit as jit_
from ..errors import ScenarioError, UsageError
from ..interrupts import check, interrupts_held, watching
from ..loops import sampled_estimator
from ..registry.entries import estimator_names, get_estimator, get_law
from ..run.simulation import simulate
from ..safedir import Folder, file_in
from ..scenario.bounds import check_count, limit_hint, limits
from ..scenario.files import as_scenario
from ..scenario.spec import Scenario

__all__ = [
    "COLUMNS",
    "SIGMA",
    "MIN_SIGMA",
    "RUNS",
    "SEED",
    "HORIZON_FRAMES",
    "default_sigma",
    "default_horizons",
    "NoiseStudy",
    "check_options",
    "crlb",
    "noise_inputs",
    "noise_study",
]

#: Columns of ``noise.csv``.
COLUMNS = ("estimator", "horizon_s", "rms_rel_err", "crlb_rel_err", "ratio")

#: Defaults of :func:`noise_study` and ``visctrl noise``: pixel noise per axis
#: (px) where the camera has none of its own (:func:`default_sigma`), number
#: of runs, seed, and the horizons after ``t0`` in the camera's frames, those
#: within the run (:func:`default_horizons`).
SIGMA = 0.5
RUNS = 200
SEED = 0
HORIZON_FRAMES = (10, 100, 1000)

#: The least pixel noise a study takes (px): the bound is made of its square,
#: which must not underflow to zero.
MIN_SIGMA = 1e-150

#: Frames per call of the compiled chunk, and runs mapped side by side in it:
#: the memory of a study is that of one chunk, whatever its length and runs.
FRAME_CHUNK = 512
RUN_BATCH = 50

#: Frame-runs per estimator from which the chunks are compiled through the C
#: compiler: the paper case (1001 frames, 200 runs, five estimators) takes
#: 1.5-1.7 s in CasADi's virtual machine, 0.6 s compiled from the cache, but
#: 4-8 s compiling first (``benchmarks/bench_noise.py``), so a first study
#: pays for the compiler only from about a million frame-runs.
JIT_MIN_FRAME_RUNS = 1_000_000


def crlb(w, sigma: float, xi: complex) -> np.ndarray:
    """Cramér–Rao bound on ``|xi_hat - xi| / |xi|`` after each frame.

    For the model ``z_j = xi w_j + c + n_j`` (``c`` unknown, ``n_j`` complex
    Gaussian with ``sigma`` per axis), the frames ``0 .. k`` bound the mean
    square error of any unbiased estimate of ``xi`` by
    ``2 sigma^2 / sum_j |w_j - w_bar|^2``; this returns the square root of it
    over ``|xi|`` for each ``k``, ``inf`` where the frames do not move.

    Parameters
    ----------
    w : array_like
        The frames' regressors: complex (``n``), or real pairs (``n x 2``).
    sigma : float
        Noise per axis (px).
    xi : complex
        The true ``xi``.

    Returns
    -------
    ndarray
        ``n`` relative bounds, non-increasing.

    Examples
    --------
    >>> crlb([0.0, 1.0], 1.0, 2.0)  # sum |w - w_bar|^2 = 1/2: sqrt(2 / (1/2)) / 2
    array([inf,  1.])
    """
    w = np.asarray(w)
    if w.ndim == 2:
        w = w[:, 0] + 1j * w[:, 1]
    w = w.astype(complex).reshape(-1)
    if w.size == 0:
        return np.zeros(0)
    # Centred on the first frame, where the integrated velocity starts: the
    # running sums then cancel no more than the motion itself.
    d = w - w[0]
    n = np.arange(1, d.size + 1)
    spread = np.cumsum(np.abs(d) ** 2) - np.abs(np.cumsum(d)) ** 2 / n
    spread = np.maximum(spread, 0.0)
    with np.errstate(divide="ignore"):
        return np.sqrt(2.0 * sigma**2 / spread) / abs(xi)


def noise_inputs(seed: int, run: int):
    """The noise generator of run ``run``: ``numpy.random.default_rng`` on its own stream.

    Run ``r`` draws from child ``r`` of ``numpy.random.SeedSequence(seed)``
    (independent of how many runs there are), frame by frame, the two axes of
    a frame together: ``sigma * rng.standard_normal((frames, 2))``.

    Parameters
    ----------
    seed : int
        The study's seed.
    run : int
        The run's number (from 0).

    Examples
    --------
    >>> a = noise_inputs(0, 3).standard_normal((4, 2))
    >>> b = noise_inputs(0, 3).standard_normal((2, 2))
    >>> bool((a[:2] == b).all())
    True
    """
    child = np.random.SeedSequence(seed, spawn_key=(int(run),))
    return np.random.default_rng(child)


@dataclass
class NoiseStudy:
    """The outcome of :func:`noise_study`.

    Attributes
    ----------
    estimators : tuple of str
        The estimators, in the order of the table.
    sigma : float
        Pixel noise per axis (px).
    runs : int
        Runs done (fewer than asked if the study was interrupted).
    seed : int
        The seed of the noise (``visctrl.studies.noise_inputs``).
    horizons : tuple of float
        Times after ``t0`` (s) tabulated.
    t0 : float
        Start of the estimation (s).
    time : ndarray
        Frame times (s).
    rms : dict of str to ndarray
        RMS over the runs of ``|xi_hat - xi| / |xi|`` at every frame, per estimator.
    bound : ndarray
        The Cramér–Rao bound on the same at every frame (:func:`crlb`).
    scenario : Scenario
        The sampled scenario whose noise-free loop gave the frames.
    complete : bool
        Whether every run asked for was done.
    """

    estimators: tuple[str, ...]
    sigma: float
    runs: int
    seed: int
    horizons: tuple[float, ...]
    t0: float
    time: np.ndarray
    rms: dict[str, np.ndarray]
    bound: np.ndarray
    scenario: Scenario
    complete: bool = True

    def index(self, horizon: float) -> int:
        """The frame at ``t0 + horizon`` (the last one at or before it).

        Parameters
        ----------
        horizon : float
            Time after ``t0`` (s).
        """
        T = self.scenario.camera.frame_period
        return int(math.floor((self.t0 + horizon - self.time[0]) / T + 1e-6))

    @property
    def rows(self) -> list[dict]:
        """The table: one row per estimator and horizon, columns ``visctrl.studies.COLUMNS``."""
        out = []
        for name in self.estimators:
            for h in self.horizons:
                k = self.index(h)
                rms, bound = float(self.rms[name][k]), float(self.bound[k])
                out.append(
                    dict(
                        estimator=name,
                        horizon_s=h,
                        rms_rel_err=rms,
                        crlb_rel_err=bound,
                        ratio=rms / bound,
                    )
                )
        return out

    def efficient_band(self, level: float = 0.95) -> tuple[float, float]:
        """Where an efficient estimator's ratio to the bound falls, with probability ``level``.

        Its error is circular complex Gaussian with ``E|e|^2`` the bound's
        square, so ``runs RMS^2 / bound^2`` is Gamma(runs): a ratio outside
        this band (below 1 too) says more than the Monte Carlo's scatter.

        Parameters
        ----------
        level : float
            The probability, in (0, 1).

        Examples
        --------
        >>> from scipy import stats
        >>> lo, hi = (float(v) for v in np.sqrt(stats.gamma.ppf([0.025, 0.975], 200) / 200))
        >>> round(lo, 3), round(hi, 3)
        (0.931, 1.069)
        """
        from scipy import stats

        if not 0 < level < 1:
            raise ValueError(f"level: expected a probability in (0, 1), got {level!r}")
        tail = (1 - level) / 2
        lo, hi = np.sqrt(stats.gamma.ppf([tail, 1 - tail], self.runs) / self.runs)
        return float(lo), float(hi)

    def best(self, horizon: float) -> dict:
        """The row of the estimator closest to the bound at ``horizon``.

        Parameters
        ----------
        horizon : float
            Time after ``t0`` (s), one of the study's ``horizons``.
        """
        rows = [r for r in self.rows if r["horizon_s"] == horizon]
        return min(rows, key=lambda r: r["ratio"] if math.isfinite(r["ratio"]) else math.inf)

    def to_csv(self, path: str | os.PathLike | Folder) -> Path:
        """Write the table: one row per estimator and horizon, ``noise.COLUMNS``; return its path.

        ``path`` is the file, or a ``visctrl.safedir.Folder`` to write
        ``noise.csv`` in.

        Parameters
        ----------
        path : str, os.PathLike or Folder
            The file, or the folder to write ``noise.csv`` in.
        """
        folder, name = file_in(path, "noise.csv")
        with folder.open(name, newline="") as fh:
            writer = csv.DictWriter(fh, fieldnames=list(COLUMNS))
            writer.writeheader()
            for row in self.rows:
                writer.writerow(
                    {k: (f"{v:.6g}" if isinstance(v, float) else v) for k, v in row.items()}
                )
        return path


# ------------------------------------------------------------------------- options
def default_sigma(scenario: Scenario) -> float:
    """The noise study's pixel noise by default: the camera's ``noise_px``, else ``SIGMA``.

    Parameters
    ----------
    scenario : Scenario
        The scenario studied.

    Examples
    --------
    >>> s = Scenario.paper().replace(camera={"frame_rate": 60.0, "noise_px": 1.5})
    >>> default_sigma(s), default_sigma(Scenario.paper())
    (1.5, 0.5)
    """
    noise = scenario.camera.noise_px
    return float(noise) if noise > 0 else SIGMA


def default_horizons(scenario: Scenario) -> tuple[float, ...]:
    """The noise study's horizons by default: ``HORIZON_FRAMES`` frames after ``t0``.

    Those within the run, and the run's end where a longer one is left out.

    Parameters
    ----------
    scenario : Scenario
        A scenario with a sampled camera.

    Examples
    --------
    >>> s = Scenario.paper().replace(camera={"frame_rate": 60.0})
    >>> [round(h, 4) for h in default_horizons(s)]
    [0.1667, 1.6667, 6.0]
    """
    T = scenario.camera.frame_period
    room = scenario.simulation.duration - scenario.identifier.t0
    if T is None:
        raise ScenarioError("camera.frame_rate: the noise study needs a sampled camera")
    hs = [k * T for k in HORIZON_FRAMES if k * T <= room * (1 + 1e-9)]
    if len(hs) < len(HORIZON_FRAMES) and (not hs or hs[-1] < room * (1 - 1e-9)):
        hs.append(room)
    return tuple(hs)


def check_options(
    scenario: Scenario,
    *,
    sigma: float | None = None,
    runs: int = RUNS,
    seed: int = SEED,
    horizons: Sequence[float] | None = None,
    estimators: Sequence[str] | None = None,
    flag: str = "",
) -> tuple[float, int, int, tuple[float, ...], tuple[str, ...]]:
    """The options of :func:`noise_study`, checked against ``scenario``.

    Returns ``(sigma, runs, seed, horizons, estimators)``; a bad value is a
    :class:`visctrl.ScenarioError` (a ``ValueError``) naming the option, as
    ``flag + name`` (``flag="--"`` for the command line): ``sigma`` from
    :data:`MIN_SIGMA` to ``limits().max_pixels``, at most ``limits().max_runs``
    runs (:class:`visctrl.scenario.Limits`).  The scenarios the study will run
    are built here, so that none of them fails once the work has started.

    Parameters
    ----------
    scenario : Scenario
        A scenario with a sampled camera.
    sigma : float, optional
        Pixel noise per axis (px); default :func:`~visctrl.studies.noise.default_sigma`.
    runs : int
        Noisy runs per estimator.
    seed : int
        Seed of the noise (:func:`noise_inputs`).
    horizons : sequence of float, optional
        Times after ``t0`` (s) to tabulate; default :func:`~visctrl.studies.noise.default_horizons`.
    estimators : sequence of str, optional
        Registry names of the estimators to compare (default: every registered one).
    flag : str
        Prefix of the option names in the messages (``"--"`` for the command line).

    Examples
    --------
    >>> s = Scenario.paper().replace(camera={"frame_rate": 1000.0})
    >>> check_options(s, horizons=[0.01], estimators=["paper"])
    (0.5, 200, 0, (0.01,), ('paper',))
    """

    def bad(name, text):
        return UsageError(f"{flag}{name}: {text}")

    cam = scenario.camera
    if not cam.sampled:
        raise ScenarioError(
            "camera.frame_rate: the noise study needs a sampled camera; set it in the "
            "scenario (or give --frame-rate on the command line)"
        )
    sigma = default_sigma(scenario) if sigma is None else sigma
    horizons = default_horizons(scenario) if horizons is None else horizons
    if not isinstance(sigma, numbers.Real) or isinstance(sigma, bool):
        raise bad("sigma", f"must be a number of pixels, got {sigma!r}")
    if not (math.isfinite(sigma) and sigma > 0):
        raise bad("sigma", f"must be a finite number of pixels > 0, got {sigma}")
    if sigma < MIN_SIGMA:
        raise bad(
            "sigma",
            f"{sigma:g} px is below {MIN_SIGMA:g} px: its square, of which the bound is made, "
            f"would vanish in double precision",
        )
    bound = limits().max_pixels
    if sigma > bound:
        why = f"not a physical value ({limit_hint('max_pixels')})"
        raise bad("sigma", f"{sigma:g} px is beyond {bound:g} px, {why}")
    for name, value, low in (("runs", runs, 1), ("seed", seed, 0)):
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < low:
            raise bad(name, f"must be an integer >= {low}, got {value!r}")
    check_count(f"{flag}runs", runs, "max_runs", "runs", error=UsageError)
    if cam.jump:
        raise ScenarioError(
            "camera.jump: the noise study's bound is for one camera; remove the jumps"
        )
    try:
        hs = tuple(float(h) for h in horizons)
    except (TypeError, ValueError):
        raise bad("horizons", f"expected a sequence of seconds, got {horizons!r}") from None
    if not hs:
        raise bad("horizons", "give at least one")
    if len(set(hs)) != len(hs):
        twice = sorted({h for h in hs if hs.count(h) > 1})
        raise bad("horizons", f"{', '.join(f'{h:g}' for h in twice)} given twice")
    hs = tuple(sorted(hs))
    T, t0 = cam.frame_period, scenario.identifier.t0
    end = scenario.simulation.duration
    for h in hs:
        if not (math.isfinite(h) and h >= T * (1 - 1e-9)):
            raise bad(
                "horizons",
                f"each must be at least one frame ({T:g} s) after identifier.t0, got {h:g}",
            )
        if t0 + h > end * (1 + 1e-9):
            raise bad(
                "horizons",
                f"{h:g} s after identifier.t0 ({t0:g} s) is past simulation.duration "
                f"({end:g} s); lengthen the scenario",
            )
    known = estimator_names()
    if estimators is None:
        names = known
    else:
        names = (estimators,) if isinstance(estimators, str) else tuple(estimators)
    if not names:
        raise bad("estimators", "give at least one")
    twice = sorted({n for n in names if names.count(n) > 1})
    if twice:
        raise bad("estimators", f"{', '.join(map(repr, twice))} named twice")
    for name in names:
        if name not in known:
            raise bad("estimators", f"unknown estimator {name!r} (known: {', '.join(known)})")
    # The scenarios the study will run, built now: an error is found before any work.
    try:
        clean = _clean(scenario, hs[-1])
    except ScenarioError as err:
        raise bad("horizons", f"the run up to {t0 + hs[-1]:g} s: {err}") from None
    for name in names:
        _estimator_scenario(clean, name, float(sigma))
    return float(sigma), int(runs), int(seed), hs, tuple(names)


# --------------------------------------------------------------------------- study
def _clean(scenario: Scenario, horizon: float) -> Scenario:
    """The noise-free scenario up to ``t0 + horizon`` (whole frames)."""
    T = scenario.camera.frame_period
    frames = math.ceil((scenario.identifier.t0 + horizon) / T - 1e-6)
    return scenario.replace(
        camera={"noise_px": 0.0, "quantize": False, "drop_rate": 0.0},
        simulation={"duration": frames * T, "backend": "compiled"},
    )


def _estimator_scenario(scenario: Scenario, form: str, sigma: float) -> Scenario:
    """The scenario of one estimator's study: its form, and the study's noise level."""
    # The noise level is what a residual reset's threshold is in units of; a
    # reset restarts a window, which only the windowed forms have.
    est = get_estimator(form)
    idn = {"form": form} if est.windowed else {"form": form, "reset": "never"}
    # The estimator's own estimate at every frame, against the bound: no
    # excitation guard holding it at the prior.
    idn["excitation"] = 0.0
    sections = {"camera": {"noise_px": sigma}, "identifier": idn}
    if not est.serves(get_law(scenario.controller.law)):
        # The estimator runs open loop, on the frames of a run made beforehand:
        # the law it would feed is of no account (the calibrated PI law stands in).
        sections["controller"] = {"law": "calibrated-pi"}
    return scenario.replace(**sections)


class _Estimator:
    """One estimator's discrete block as a compiled chunk: frames rolled, runs mapped."""

    def __init__(self, scenario: Scenario, form: str, sigma: float, signals, batch, jit):

        sc = _estimator_scenario(scenario, form, sigma)
        b = sampled_estimator(sc).visctrl_block
        self.name, self.x0, self.p = form, b.x0, b.p_values
        # The block's inputs from the noise-free run: the measured point (NaN
        # where no frame arrived) as 0 with frame = 0, as the loop carries it.
        rows = []
        for label in b.inputs:
            v = np.asarray(signals[label], dtype=float)
            rows.append(np.nan_to_num(v, nan=0.0) if label.startswith("xm[") else v)
        self.inputs = np.vstack(rows)
        self.noisy = [b.inputs.index(f"xm[{i}]") for i in range(2)]
        self.frame = b.inputs.index("frame[0]")
        self.chunk = self._chunk(b, batch, jit)

    @staticmethod
    def _chunk(b, batch: int, jit: bool) -> ca.Function:
        K = FRAME_CHUNK
        t, x, u, p = b.t, b.x, b.u, b.p
        # A sampled block decides its law at the frame: ts = t.
        xn, y = ca.substitute([b.dx, b.y], [b.ts], [t])
        xi = ca.SX.sym("xi", 2)
        e = y[0:2] - xi  # xi comes first among an estimator's outputs
        err2 = (e[0] ** 2 + e[1] ** 2) / (xi[0] ** 2 + xi[1] ** 2)
        step = ca.Function("noise_step", [x, t, u, p, xi], [xn, err2])
        acc = step.mapaccum("noise_frames", K, [0], [0])
        x0, T = ca.MX.sym("x0", x.numel()), ca.MX.sym("t", 1, K)
        U, N = ca.MX.sym("u", u.numel(), K), ca.MX.sym("noise", u.numel(), K)
        P, XI = ca.MX.sym("p", p.numel()), ca.MX.sym("xi", 2)
        X, E = acc(x0, T, U + N, ca.repmat(P, 1, K), ca.repmat(XI, 1, K))
        one = ca.Function("noise_chunk", [x0, T, U, N, P, XI], [X[:, -1], E])
        # The frames' times and clean inputs, the parameters and xi are shared by the runs.
        fn = one.map(f"noise_chunk_{b.name}_{batch}", "serial", batch, [1, 2, 4, 5], [])
        if jit:
            try:
                return jit_.compiled_function(fn)
            except jit_.CacheError:
                raise
            except (RuntimeError, OSError):
                pass  # CasADi's virtual machine computes the same
        return fn


def _run_batch(models, noise_of, time, xi, batch, n):
    """Squared relative errors summed over the ``n`` runs of one batch, per estimator."""
    K, N = FRAME_CHUNK, time.size
    T = time[1] - time[0]
    sums = {m.name: np.zeros(N) for m in models}
    states = {m.name: np.tile(m.x0[:, None], (1, batch)) for m in models}
    for start in range(0, N, K):
        m_cols = min(K, N - start)
        t = time[0] + (start + np.arange(K)) * T
        noise = np.zeros((2, batch * K))
        for r, draws in enumerate(noise_of(m_cols)):
            noise[:, r * K : r * K + m_cols] = draws.T
        for m in models:
            U = np.zeros((m.inputs.shape[0], K))
            U[:, :m_cols] = m.inputs[:, start : start + m_cols]  # past the end: no frame
            Nz = np.zeros((m.inputs.shape[0], batch * K))
            Nz[m.noisy] = noise
            x, E = m.chunk(states[m.name], t[None, :], U, Nz, m.p, xi)
            check()  # an interrupt CasADi's argument conversion took for a type mismatch
            states[m.name] = np.array(x)
            E = np.array(E).reshape(batch, K)[:n, :m_cols]
            sums[m.name][start : start + m_cols] += E.sum(axis=0)
    return sums


def _bound_curve(scenario: Scenario, signals: dict, time: np.ndarray, sigma: float) -> np.ndarray:
    """The bound at every frame from the frames delivered by then (:func:`crlb`)."""
    cam = scenario.camera
    T, L, t0 = cam.frame_period, cam.latency_frames, scenario.identifier.t0
    # The end point at each frame, as the arm's velocity over the frames integrates it.
    w = T * np.cumsum(signals["vel[0]"] + 1j * signals["vel[1]"])
    k = np.arange(time.size)
    taken = k - L  # the frame delivered at k was taken L frames earlier
    used = (signals["frame[0]"] > 0.5) & (taken >= 0)
    used &= time[np.maximum(taken, 0)] >= t0 - 1e-9 * T
    b = crlb(w[taken[used]], sigma, cam.xi)
    count = np.cumsum(used)
    out = np.full(time.size, np.inf)
    out[count > 0] = b[count[count > 0] - 1]
    return out


def noise_study(
    scenario: Scenario | str | os.PathLike,
    sigma: float | None = None,
    runs: int = RUNS,
    seed: int = SEED,
    horizons: Sequence[float] | None = None,
    estimators: Sequence[str] | None = None,
    *,
    progress: bool = False,
    jit: bool | None = None,
) -> NoiseStudy:
    """Every estimator under pixel noise, against the Cramér–Rao bound.

    The sampled scenario's loop is run once without noise (compiled back end,
    the camera's own ``noise_px``, ``quantize`` and ``drop_rate`` off), up to
    ``t0 + max(horizons)``; each estimator's discrete block then runs open
    loop on the frames it delivered plus ``sigma`` of Gaussian noise per axis,
    with the same velocities, for ``runs`` noise draws (``visctrl.studies.noise_inputs``;
    the same draws for every estimator).  The RMS over the runs of
    ``|xi_hat - xi| / |xi|`` and the bound (:func:`crlb`) are kept at every
    frame and tabulated at ``t0 + horizon``.

    Parameters
    ----------
    scenario : Scenario or path
        A sampled scenario (``camera.frame_rate``) without camera jumps, whose
        duration reaches ``identifier.t0 + max(horizons)``.
    sigma : float, optional
        Pixel noise per axis (px); default the camera's ``noise_px``, or
        ``SIGMA`` where it has none (:func:`~visctrl.studies.noise.default_sigma`).
    runs : int
        Noise draws.
    seed : int
        Seed of the draws.
    horizons : sequence of float, optional
        Times after ``identifier.t0`` (s) for the table, at least a frame;
        default 10, 100 and 1000 frames, those within the run, and its end
        where a longer one is left out (:func:`~visctrl.studies.noise.default_horizons`).
    estimators : sequence of str, optional
        Estimator forms (default: every registered one).
    progress : bool
        Show a progress bar.
    jit : bool, optional
        Compile the chunks through the C compiler (default: where the study
        is large enough to pay for it, ``visctrl.studies.noise.JIT_MIN_FRAME_RUNS``).

    Returns
    -------
    NoiseStudy

    Raises
    ------
    ScenarioError
        For a bad option (named) or a scenario the study cannot take.
    SimulationError
        If the noise-free loop fails.
    KeyboardInterrupt
        With ``partial``, the study over the batches of runs finished (None
        if it was stopped before the first).

    Examples
    --------
    >>> s = Scenario.paper().replace(camera={"frame_rate": 1000.0})
    >>> st = noise_study(s, runs=4, horizons=[0.02], estimators=["least-squares"])
    >>> row = st.rows[0]
    >>> row["estimator"], row["horizon_s"], 0.2 < row["ratio"] < 3
    ('least-squares', 0.02, True)
    """

    scenario = as_scenario(scenario)
    sigma, runs, seed, horizons, names = check_options(
        scenario, sigma=sigma, runs=runs, seed=seed, horizons=horizons, estimators=estimators
    )
    clean = _clean(scenario, max(horizons))
    try:
        result = simulate(clean)
    except KeyboardInterrupt as err:
        # The run's partial result is not a study's: no run of the study was done.
        err.partial = None
        raise
    time, signals = result.time, result.signals
    xi = np.array([clean.camera.xi.real, clean.camera.xi.imag])
    batch = min(runs, RUN_BATCH)
    if jit is None:
        jit = jit_.compiler() is not None and time.size * runs >= JIT_MIN_FRAME_RUNS
    models = [_Estimator(clean, name, sigma, signals, batch, bool(jit)) for name in names]
    study = NoiseStudy(
        estimators=names,
        sigma=sigma,
        runs=0,
        seed=seed,
        horizons=horizons,
        t0=clean.identifier.t0,
        time=time,
        rms={name: np.full(time.size, np.nan) for name in names},
        bound=_bound_curve(clean, signals, time, sigma),
        scenario=clean,
        complete=False,
    )
    totals = {name: np.zeros(time.size) for name in names}
    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(total=runs, unit="run", desc="noise", leave=False)
    try:
        # Left before ``partial`` is set: an interrupt stops the runs, not what follows.
        with watching():
            for first in range(0, runs, batch):
                n = min(batch, runs - first)
                gens = [noise_inputs(seed, r) for r in range(first, first + n)]

                def noise_of(frames, gens=gens):
                    return [sigma * g.standard_normal((frames, 2)) for g in gens]

                sums = _run_batch(models, noise_of, time, xi, batch, n)
                # A batch counts once every estimator has it: the runs stay the same for all.
                with interrupts_held():
                    for name in names:
                        totals[name] += sums[name]
                        study.rms[name] = np.sqrt(totals[name] / (study.runs + n))
                    study.runs += n
                if bar is not None:
                    bar.update(n)
    except KeyboardInterrupt as err:
        err.partial = study
        raise
    finally:
        if bar is not None:
            bar.close()
    study.complete = True
    return study
