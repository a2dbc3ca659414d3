"""Train a 5-minute agent (a profile with a slot observation) with the fast trainer.

The same trainer as the hourly agents (`fast_dqn`, CleanRL-style, SB3's DQN algorithm), fed a
`SlotTable`: one row per slot and reachable level. The checkpoint with the best greedy reward
on the validation hours is kept; the test hours are never looked at. The result is an ordinary
bundle (`policy.zip` + `manifest.json`) that the daemon's loader reads.
"""

from __future__ import annotations

import dataclasses
import functools
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from numpy.typing import NDArray

from controller.core.deviation_model import DeviationModel, select_deviation_model
from controller.core.home_energy import NetLoad, require_reads_every
from controller.core.home_planners import FORECAST_DAYS as HISTORY_DAYS
from controller.core.home_rollout import HomeMarket
from controller.core.intra_hour import IntraHourMarket
from controller.core.profiles import DqnSettings, Profile, get_profile
from controller.core.slot_observation import SlotObservationBuilder
from controller.core.slots import DEFAULT_TIMING, SlotTiming
from controller.core.timestamps import HOUR_S, format_iso_utc
from controller.model.bundle import CURVE_FILE, MANIFEST_FILE, Manifest, write_manifest
from controller.model.deviation import save_deviation_model
from controller.price_files import atomic_write_text
from simulator.training.agents import TableFit, fit_and_save, new_model
from simulator.training.fast_dqn import EvalPoint
from simulator.training.home_table import HomeSlotTable, build_home_table
from simulator.training.model_prints import simulated_market
from simulator.training.slot_table import SlotTable, build_slot_table

__all__ = ["SlotAgentRun", "SlotSpaces", "slot_run_from_files", "train_slot_agent"]

SLOT_STEPS = 300_000
SLOT_EVAL_EVERY = 10_000


class SlotSpaces(gym.Env[NDArray[np.float32], np.int64]):
    """The observation and action spaces of a slot agent, for building the SB3 model only:
    training runs on tables, so this env is never stepped."""

    def __init__(self, length: int) -> None:
        self.observation_space = gym.spaces.Box(-1e3, 1e3, shape=(length,), dtype=np.float32)
        self.action_space = gym.spaces.Discrete(3)

    def step(self, action: np.int64) -> Any:
        """Not an environment: the slot trainer steps through a table."""
        raise NotImplementedError("SlotSpaces only carries spaces; train with a SlotTable")


@dataclass(frozen=True)
class SlotAgentRun:
    """What to train: profile, the market, train and validation hours, seed, budget."""

    profile: str
    market: IntraHourMarket
    train_hours: tuple[int, int]
    validation_hours: tuple[int, int]
    seed: int
    steps: int = SLOT_STEPS
    eval_every: int = SLOT_EVAL_EVERY
    settings: DqnSettings | None = None
    timing: SlotTiming = field(default=DEFAULT_TIMING)
    training_sha256: str = ""
    deviation_model: DeviationModel | None = None
    """The model a `da5-sdp` hint plans on and simulated prints are drawn from; None: fitted
    on the training hours when the run needs one (`select_deviation_model`)."""
    simulated_days: int = 0
    """Train on this many days the deviation model simulates (model_prints.py) instead of
    the real training hours; the checkpoint is still chosen on the real validation hours."""
    model_hours: tuple[int, int] | None = None
    """Hours the deviation model is fitted on and simulated days copy their day-ahead prices
    from (default: the training hours; they may include the validation hours, never a test)."""
    home_load: NetLoad | None = None
    """The home's metered load (and PV) a `da5-home` agent lives with (core/home_energy.py);
    it must cover the week before the training and validation hours too (the forecasts)."""

    @property
    def fit_hours(self) -> tuple[int, int]:
        """`model_hours`, or the training hours."""
        return self.model_hours or self.train_hours

    def __post_init__(self) -> None:
        (a, b), (c, d) = self.train_hours, self.validation_hours
        if not (a < b and c < d and (b <= c or d <= a)):
            raise ValueError("train and validation hours must be non-empty and not overlap")
        if self.simulated_days < 0:
            raise ValueError("simulated_days must be ≥ 0")
        home = self.profile_spec.home is not None
        if home != (self.home_load is not None):
            raise ValueError(
                f"profile {self.profile}: a home profile trains with the home's load "
                "(--load FILE), and only a home profile does"
            )
        if home and self.simulated_days:
            raise ValueError("a home profile trains on real prints (no --simulated-days)")
        if self.home_load is not None:
            require_reads_every(self.home_load, self.profile_spec.cadence.step_s, self.profile)

    @property
    def needs_deviation_model(self) -> bool:
        """The hint plans on a model, or the training prints are drawn from one."""
        spec = self.profile_spec.slot_observation
        return self.simulated_days > 0 or (spec is not None and spec.needs_deviation_model)

    @functools.cached_property
    def fitted_model(self) -> DeviationModel | None:
        """The run's deviation model (given, or fitted on the training hours only)."""
        if self.deviation_model is not None or not self.needs_deviation_model:
            return self.deviation_model
        return select_deviation_model(self.market, *self.fit_hours)[0]

    @property
    def profile_spec(self) -> Profile:
        """The profile, which must decide 5-minute slots."""
        profile = get_profile(self.profile)
        if profile.slot_observation is None:
            raise ValueError(f"profile {self.profile!r} decides hours, not 5-minute slots")
        return profile

    def builder(self) -> SlotObservationBuilder:
        """The observation builder of this run's profile on its market."""
        profile = self.profile_spec
        assert profile.slot_observation is not None
        return SlotObservationBuilder(
            profile.slot_observation,
            profile.battery,
            profile.cadence,
            self.fitted_model,
            home_rule=profile.home,
        )

    def table(self, hours: tuple[int, int], progress: bool = False) -> SlotTable | HomeSlotTable:
        """The slot table of hours [first, last) (a home table for a home profile)."""
        if self.home_load is not None:
            return self.home_table(hours, progress)
        return build_slot_table(self.builder(), self.market, *hours, self.timing, progress)

    def home_market(self, hours: tuple[int, int]) -> tuple[HomeMarket, NDArray[np.float64]]:
        """The home market of hours [first, last) and the week of net load before it."""
        assert self.home_load is not None
        cadence = self.profile_spec.cadence
        market = HomeMarket.over_hours(
            self.market.billed_cents_per_kwh,
            self.market.start_utc,
            self.home_load,
            cadence,
            *hours,
        )
        steps = HISTORY_DAYS * 24 * cadence.steps_per_hour
        start = market.start_utc - steps * cadence.step_s
        return market, self.home_load.net_kwh(start, steps, cadence.step_s)

    def home_table(self, hours: tuple[int, int], progress: bool = False) -> HomeSlotTable:
        """The home table of hours [first, last)."""
        market, history = self.home_market(hours)
        return build_home_table(
            self.builder(), self.market, market, hours[0], history, self.timing, progress
        )

    def training_table(self, progress: bool = False) -> SlotTable | HomeSlotTable:
        """The table the network learns on: the real training hours, or the simulated days."""
        if self.simulated_days == 0:
            return self.table(self.train_hours, progress)
        assert self.fitted_model is not None  # needs_deviation_model
        market = simulated_market(
            self.market, self.fitted_model, self.fit_hours, self.simulated_days, self.seed
        )
        return build_slot_table(self.builder(), market, 48, market.hours, self.timing, progress)


def train_slot_agent(
    run: SlotAgentRun,
    out: Path,
    tables: tuple[SlotTable | HomeSlotTable, SlotTable | HomeSlotTable] | None = None,
    progress: bool = False,
    name: str = "",
    refit_through_validation: bool = False,
) -> Manifest:
    """Train, keep the best validation checkpoint, write `<out>/{policy.zip,manifest.json}`.

    `tables` (train, validation) can be passed in so seeds share one build; `name` is the
    bundle's name (default: the output directory's). `refit_through_validation` (retrain):
    once the checkpoint is chosen, the bundle's deviation model is refitted on the training
    and the validation hours — every day before the days the bundle is then scored on.
    """
    started = time.monotonic()
    profile = run.profile_spec
    settings = run.settings or profile.training
    train_table, validation_table = tables or (
        run.training_table(progress),
        run.table(run.validation_hours, progress),
    )
    model = new_model(profile, SlotSpaces(profile.observation_length), settings, run.seed)  # type: ignore[arg-type]
    fit = TableFit(train_table, validation_table, settings, run.steps, run.eval_every, run.seed)
    curve = fit_and_save(model, fit, out, progress)
    manifest = _write_bundle(run, out, name or out.name, profile, settings, curve, started)
    if refit_through_validation and manifest.deviation_model is not None:
        manifest = _refit_model(run, out, manifest)
    return manifest


def _refit_model(run: SlotAgentRun, out: Path, manifest: Manifest) -> Manifest:
    """The bundle's model refitted (`select_deviation_model`) on the training hours through
    the end of the validation hours; the policy and its hash are unchanged."""
    hours = (min(run.fit_hours[0], run.validation_hours[0]), run.validation_hours[1])
    model, _ = select_deviation_model(run.market, *hours)
    fitted = tuple(run.market.hour_start_utc(h) for h in hours)
    entry = save_deviation_model(out, model, *fitted)
    refitted = manifest.model_copy(update={"deviation_model": entry})
    atomic_write_text(out / MANIFEST_FILE, refitted.dump())
    return refitted


def _write_bundle(
    run: SlotAgentRun,
    out: Path,
    name: str,
    profile: Profile,
    settings: DqnSettings,
    curve: list[EvalPoint],
    started: float,
) -> Manifest:
    best = max(curve, key=lambda p: p.reward_cents)
    first, last = run.train_hours
    deviation = None
    if run.fitted_model is not None:  # beside the policy, with the hours it was fitted on
        fitted = tuple(run.market.hour_start_utc(h) for h in run.fit_hours)
        deviation = save_deviation_model(out, run.fitted_model, *fitted)
    manifest = write_manifest(
        out,
        name=name,
        profile=profile,
        training_series={
            "name": run.market.name,
            "sha256": run.training_sha256,
            "start_utc": format_iso_utc(run.market.hour_start_utc(first)),
            "end_utc": format_iso_utc(run.market.hour_start_utc(last)),
            "hours": last - first,
        },
        hyperparameters=settings.as_dict()
        | {
            "trainer": "simulator.training.fast_dqn",
            "cadence": profile.cadence.name,
            "publication_delay_s": run.timing.publication_delay_s,
            "decision_delay_s": run.timing.decision_delay_s,
            "simulated_days": run.simulated_days,
        },
        seed=run.seed,
        steps=run.steps,
        evaluation={
            "every_steps": run.eval_every,
            "validation_period": "{}..{}".format(
                *(format_iso_utc(run.market.hour_start_utc(h)) for h in run.validation_hours)
            ),
            "best_step": best.step,
            "best_validation_usd": best.reward_cents / 100,
            "train_wall_s": time.monotonic() - started,
        },
        net_arch=settings.net_arch,
        deviation_model=deviation,
    )
    rows = ["step,validation_usd,elapsed_s"] + [
        f"{p.step},{p.reward_cents / 100:.6f},{p.elapsed_s:.2f}" for p in curve
    ]
    atomic_write_text(out / CURVE_FILE, "\n".join(rows) + "\n")
    return manifest


def _split_hours(
    market: IntraHourMarket, train_from: str | None, validate_from: str, validate_until: str | None
) -> tuple[int, int, int]:
    """(first training hour, first and end validation hour) of `train`'s ISO options."""
    from controller.core.timestamps import parse_iso_utc

    def hour_at(iso: str) -> int:
        return min(market.hours, max(0, (parse_iso_utc(iso) - market.start_utc) // 3600))

    first_validation = hour_at(validate_from)
    last_validation = hour_at(validate_until) if validate_until else market.hours
    first_train = max(48, hour_at(train_from)) if train_from else 48
    if first_validation < first_train + 24 or last_validation <= first_validation:
        raise ValueError(
            f"--validate-from {validate_from} leaves {max(0, first_validation - first_train)} "
            "training hours after the 48 hours of history (and --train-from); training needs "
            "at least a day, and the validation period must not be empty"
        )
    return first_train, first_validation, last_validation


def _training_market(profile: Profile, prices_path: Path, day_ahead_path: Path) -> IntraHourMarket:
    """The 5-minute prints over the day-ahead file's hours (and the 48 before them); for a
    profile that decides whole hours (`da-home`), an hourly file's prices as flat prints."""
    from controller.price_files import load_day_ahead_file, load_price_file, load_print_file

    day_ahead = load_day_ahead_file(day_ahead_path)
    if profile.cadence.decides_inside_the_hour:
        return IntraHourMarket.over_day_ahead(load_print_file(prices_path), day_ahead)
    hourly = load_price_file(prices_path)
    start = max(hourly.start_utc, day_ahead.start_utc - 48 * HOUR_S)
    end = min(hourly.end_utc, day_ahead.end_utc)
    return IntraHourMarket.from_hourly(hourly.slice_utc(start, end), day_ahead)


def slot_run_from_files(
    profile_name: str,
    prints_path: Path,
    day_ahead_path: Path | None,
    validation: tuple[str | None, str | None],
    *,
    seed: int,
    steps: int,
    eval_every: int,
    learning_rate: float | None,
    simulated_days: int = 0,
    train_from: str | None = None,
    home_load: NetLoad | None = None,
) -> SlotAgentRun:
    """`rtp-battery train --profile da5`: a 5-minute file, day-ahead prices, a validation start.

    Training uses the hours before `--validate-from` (after 48 hours of history); the
    checkpoint is chosen on the hours from then to `--validate-until` (default: the end);
    `--train-from` starts the training hours later than the first after the history. A
    deviation model (`da5-sdp`, `da5-model`) is fitted on the training hours only, so the
    validation days are unseen by the model and by the days it simulates (`retrain` refits the
    bundle's model on its validation days too once the checkpoint is chosen).
    """
    from controller.price_files import price_file_sha256

    validate_from, validate_until = validation
    if day_ahead_path is None or not validate_from:
        raise ValueError(
            f"profile {profile_name!r} decides on prints and day-ahead prices: pass "
            "--day-ahead FILE and --validate-from ISO_UTC (a validation period the training "
            "hours do not include)"
        )
    market = _training_market(get_profile(profile_name), prints_path, day_ahead_path)

    first_train, first_validation, last_validation = _split_hours(
        market, train_from, validate_from, validate_until
    )
    profile = get_profile(profile_name)
    settings = dataclasses.replace(
        profile.training, learning_rate=learning_rate or profile.training.learning_rate
    )
    return SlotAgentRun(
        profile_name,
        market,
        (first_train, first_validation),
        (first_validation, last_validation),
        seed,
        steps,
        eval_every,
        settings,
        training_sha256=price_file_sha256(prints_path),
        simulated_days=simulated_days,
        home_load=home_load,
    )
