"""The search: an Optuna study over the space's dimensions, one trial a sweep of the robustness set.

Optuna's CMA-ES sampler (the default) or its TPE sampler, both seeded, so the same seed gives the
same trial sequence (the objective is deterministic: a trial's runs are bit-reproducible). The
study lives in a journal file beside the output (optuna.storages.JournalStorage), each trial's
configuration in trials/, so an interrupted search resumes from what it saved: a finished trial is
never run again, and a trial cut short (left running) is marked failed and its point asked anew.
Trials are asked and told one at a time (ask-and-tell), with a tqdm bar of the best margin so far.
"""
from __future__ import annotations

import sys
import time
from collections.abc import Callable
from pathlib import Path

SAMPLERS = ("cmaes", "tpe")
STUDY = "tune"


def _optuna():
    try:
        import optuna
    except ImportError:
        from wmr_codegen.errors import InputError

        raise InputError("command line", "tune", 'needs Optuna: pip install "wmr-codegen[tune]"') from None
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    return optuna


def make_sampler(name: str, seed: int, x0: dict[str, float]):
    """The seeded sampler: CMA-ES from x0 (the start configuration), or multivariate TPE."""
    optuna = _optuna()
    if name == "cmaes":
        import warnings

        with warnings.catch_warnings():
            warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
            # x0 (the start configuration as the first mean) is deprecated from Optuna 4.9 and kept until
            # 6, which the tune extra excludes; without it CMA-ES would start at the middle of the ranges.
            warnings.simplefilter("ignore", FutureWarning)
            return optuna.samplers.CmaEsSampler(x0=dict(x0), seed=seed, n_startup_trials=0, warn_independent_sampling=False)
    if name == "tpe":
        import warnings

        with warnings.catch_warnings():
            warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
            return optuna.samplers.TPESampler(seed=seed, multivariate=True, n_startup_trials=10)
    raise ValueError(f"sampler must be one of {SAMPLERS} (got {name!r})")


def open_study(path: Path, sampler, resume: bool):
    """The study of the journal at `path`: new, or (resume) the saved one with its cut trials failed."""
    optuna = _optuna()
    from optuna.storages import JournalStorage
    from optuna.storages.journal import JournalFileBackend

    if resume:
        check_journal(path)  # before Optuna appends to it: after a cut line, its next record would be garbled too
    try:
        storage = JournalStorage(JournalFileBackend(str(path)))
        study = optuna.create_study(study_name=STUDY, storage=storage, sampler=sampler, direction="maximize", load_if_exists=resume)
        for t in study.get_trials(deepcopy=False, states=(optuna.trial.TrialState.RUNNING,)):
            storage.set_trial_state_values(t._trial_id, optuna.trial.TrialState.FAIL)  # cut short: asked anew
    except (ValueError, KeyError, TypeError, IndexError, AttributeError) as exc:  # json.JSONDecodeError is a ValueError
        from wmr_codegen.errors import InputError

        raise InputError(str(path), None, f"is not a readable Optuna journal ({type(exc).__name__}: {exc}); it was cut short "
                         "or changed: move it away to search afresh, or choose another --out") from None
    return study


def check_journal(path: Path) -> None:
    """Refuse a journal Optuna cannot replay: each line one JSON record, the last one ended. A journal
    cut short (a kill during a write, a full disk) would have Optuna skip the cut record and append
    the next to it, so that neither reads again."""
    import json

    from wmr_codegen.errors import InputError

    try:
        data = Path(path).read_bytes()
    except FileNotFoundError:
        return
    except OSError as exc:
        raise InputError(str(path), None, f"cannot read ({exc.strerror})") from None
    lines = data.split(b"\n")
    if lines[-1] != b"":
        raise InputError(str(path), None, f"its line {len(lines)} is cut short (no end of line): the study journal is "
                         "damaged; move it away to search afresh, or choose another --out")
    for i, line in enumerate(lines[:-1], 1):
        try:
            record = json.loads(line)
        except (ValueError, UnicodeDecodeError):
            record = None
        if not isinstance(record, dict) or "op_code" not in record:
            raise InputError(str(path), None, f"its line {i} is not an Optuna journal record: the study journal is damaged; "
                             "move it away to search afresh, or choose another --out")


def distributions(dims) -> dict:
    optuna = _optuna()
    return {d.knob: optuna.distributions.FloatDistribution(d.low, d.high, log=True) for d in dims}


def run(study, dims, evaluate: Callable[[int, dict], dict], trials: int, timeout_s: float | None,
        enqueue: dict[str, float] | None, progress: bool = True, stop_at: float | None = None) -> int:
    """Ask and tell until `trials` trials are complete, the time is up or a trial reaches `stop_at`
    (the objective's top, when it has one); returns how many ran now.

    evaluate(number, params) -> the trial's score (problem.score); its `objective` is told."""
    optuna = _optuna()
    from tqdm import tqdm

    complete = lambda: [t for t in study.get_trials(deepcopy=False) if t.state == optuna.trial.TrialState.COMPLETE]  # noqa: E731
    done = len(complete())
    if enqueue is not None and not study.get_trials(deepcopy=False):
        study.enqueue_trial(enqueue)  # the start configuration is the first trial
    dist = distributions(dims)
    t0, ran = time.monotonic(), 0
    best = max((t.value for t in complete()), default=None)
    with tqdm(total=trials, initial=done, unit="trial", disable=not progress, file=sys.stderr, dynamic_ncols=True,
              desc="tune") as bar:
        if best is not None:
            bar.set_postfix_str(f"worst margin {best:+.3f}")
        while done < trials and (timeout_s is None or time.monotonic() - t0 < timeout_s) and not (
                stop_at is not None and best is not None and best >= stop_at):
            trial = study.ask(dist)
            t_trial = time.monotonic()
            result = evaluate(trial.number, trial.params)
            trial.set_user_attr("wall_s", time.monotonic() - t_trial)
            for k in ("worst", "clipped_mean", "mean_run_worst", "success_feasible", "feasible", "runs"):
                trial.set_user_attr(k, result[k])
            trial.set_user_attr("per_bound", result["per_bound"])
            trial.set_user_attr("worst_figures", result["worst_figures"])
            study.tell(trial, result["objective"])
            done, ran = done + 1, ran + 1
            best = result["objective"] if best is None else max(best, result["objective"])
            bar.update(1)
            bar.set_postfix_str(f"worst margin {best:+.3f}")
    return ran


def trial_rows(study) -> list[dict]:
    """Every complete trial in order: number, params, objective and its figures."""
    optuna = _optuna()
    rows = []
    for t in study.get_trials(deepcopy=False):
        if t.state != optuna.trial.TrialState.COMPLETE:
            continue
        rows.append({"number": t.number, "params": dict(t.params), "objective": t.value, **t.user_attrs})
    return rows
