"""``visctrl noise``: every estimator under pixel noise against the Cramér–Rao bound."""

from __future__ import annotations

import argparse
import sys
import time

from ..scenario import load_scenario
from .exits import _EPILOG, EXIT_OK
from .options import (
    _csv_list,
    _finite_positive,
    _out_options,
    _result_folder,
    _scenario_argument,
    _set_by_option,
)


def add_parser(sub: argparse._SubParsersAction) -> None:
    """Add ``visctrl noise``'s parser to ``sub``.

    Parameters
    ----------
    sub : argparse._SubParsersAction
        The subparsers of the ``visctrl`` parser.
    """
    noise = sub.add_parser(
        "noise",
        help="every estimator under pixel noise against the Cramér–Rao bound (a sampled camera)",
        description=(
            "Run the sampled scenario's loop once without noise, then every estimator open loop "
            "on its frames plus Gaussian pixel noise, over many noise seeds; write noise.csv "
            "(estimator, horizon_s, rms_rel_err, crlb_rel_err, ratio) and noise.png (RMS "
            "relative error of xi_hat against time, with the Cramér–Rao bound). "
            "See docs/estimators.md, 'Noise study'."
        ),
        epilog=_EPILOG,
    )
    _scenario_argument(noise)
    _out_options(noise)
    noise.add_argument(
        "--sigma",
        type=float,
        default=None,
        help="pixel noise per axis, px (default: the scenario's camera.noise_px, or 0.5 "
        "where it is 0)",
    )
    noise.add_argument("--runs", type=int, default=None, help="noise seeds (default: 200)")
    noise.add_argument("--seed", type=int, default=None, help="seed of the noise (default: 0)")
    noise.add_argument(
        "--horizons",
        default=None,
        metavar="S[,S...]",
        help="times after identifier.t0 for the table, s (default: 10, 100 and 1000 frames, "
        "those within the run, and the run's end where a longer one is left out)",
    )
    noise.add_argument(
        "--estimators",
        default=None,
        metavar="FORM[,FORM...]",
        help="estimators to study (default: all registered)",
    )
    noise.add_argument(
        "--frame-rate",
        type=float,
        default=None,
        metavar="HZ",
        help="the camera's frame rate (default: the scenario's camera.frame_rate, required "
        "if the scenario has none)",
    )


def _noise(args, start: float) -> int:
    from ..studies.noise import check_options, noise_study

    scenario = load_scenario(args.scenario)
    if args.frame_rate is not None:
        rate = _finite_positive("--frame-rate", args.frame_rate)
        scenario = _set_by_option(scenario, "--frame-rate", "camera.frame_rate", rate, "Hz")
    given = {
        "sigma": args.sigma,
        "runs": args.runs,
        "seed": args.seed,
        "horizons": None
        if args.horizons is None
        else _csv_list(args.horizons, "--horizons", float),
        "estimators": None
        if args.estimators is None
        else _csv_list(args.estimators, "--estimators"),
    }
    options = {k: v for k, v in given.items() if v is not None}
    planned = check_options(scenario, **options, flag="--")[1]  # before the folder is touched
    folder = _result_folder(args)
    with folder as work:
        try:
            study = noise_study(scenario, **options, progress=sys.stderr.isatty())
        except KeyboardInterrupt as err:  # keep the runs that were done
            partial = getattr(err, "partial", None)
            if partial is not None and partial.runs:
                # Its numbers, at once; no figure (as every command that is stopped).
                _write_noise(partial, work, False)
                folder.note(**_settings(partial))
            done = partial.runs if partial is not None else 0
            folder.note(runs=done, runs_planned=planned)  # what noise.csv rests on
            raise
        folder.note(**_settings(study), runs=study.runs, runs_planned=planned)
        _write_noise(study, work, not args.no_figures)
    for h in study.horizons:
        row = study.best(h)
        print(
            f"{h:g} s: best {row['estimator']}, {row['rms_rel_err']:.3g} "
            f"(bound {row['crlb_rel_err']:.3g}, ratio {row['ratio']:.3f})"
        )
    lo, hi = study.efficient_band()
    print(
        f"{study.runs} runs (an efficient estimator's ratio falls in {lo:.3f}-{hi:.3f}, "
        f"95 %), wall {time.perf_counter() - start:.1f} s -> {folder.written}"
    )
    return EXIT_OK


def _settings(study) -> dict:
    # What noise.csv was measured under, in status.json: the figure's title
    # says it too, but a study run without figures has nothing else.
    cam = study.scenario.camera
    return {
        "sigma_px": study.sigma,
        "frame_rate": cam.frame_rate,
        "latency_frames": cam.latency_frames,
        "seed": study.seed,
        "t0": study.t0,
        "horizons_s": list(study.horizons),
        "estimators": list(study.estimators),
        # The Monte Carlo's scatter: where an efficient estimator's ratio falls.
        "efficient_ratio_95": list(study.efficient_band()) if study.runs else None,
    }


def _write_noise(study, out, figures: bool) -> None:
    study.to_csv(out)
    if figures:
        from ..plots.noise import plot_noise

        plot_noise(study, out)
