"""Trainer smoke runs (real SB3, a few thousand steps) and `evaluate` on the bundle."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from controller.cli import main
from controller.core.observation import build_observation
from controller.core.profiles import PROFILES
from controller.errors import ModelBundleError
from controller.model.bundle import read_manifest, sha256_file
from controller.model.loader import Sb3DqnPolicy
from controller.price_files import save_price_file
from simulator.training.train import TrainConfig, train
from tests.conftest import random_series

PAPER = PROFILES["paper"]


@pytest.fixture(scope="module")
def train_csv(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("prices") / "train.csv"
    save_price_file(path, random_series(24 * 21, seed=7))
    return path


@pytest.fixture(scope="module")
def bundle(train_csv: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("models") / "smoke"
    train(
        TrainConfig(prices=train_csv, out=out, steps=2000, eval_every=1000, seed=3, progress=False)
    )
    return out


def test_trainer_writes_a_valid_bundle(bundle: Path, train_csv: Path) -> None:
    manifest = read_manifest(bundle)
    assert manifest.profile == "paper" and manifest.algorithm == "DQN"
    assert manifest.steps == 2000 and manifest.seed == 3
    assert manifest.policy_sha256 == sha256_file(bundle / "policy.zip")
    assert manifest.training_series.sha256 == sha256_file(train_csv)
    assert manifest.observation.length == 49 and manifest.hyperparameters["learning_rate"] == 1e-4
    curve = (bundle / "training_curve.csv").read_text().splitlines()
    assert curve[0].startswith("step,profit_usd") and [r.split(",")[0] for r in curve[1:]] == [
        "1000",
        "2000",
    ]
    best = max(float(r.split(",")[1]) for r in curve[1:])
    assert manifest.evaluation["best_profit_usd"] == pytest.approx(best, abs=1e-6)


def test_the_kept_weights_reproduce_the_best_evaluation(bundle: Path, train_csv: Path) -> None:
    from controller.price_files import load_price_file
    from simulator.training.policy_rollout import evaluate_policy

    policy = Sb3DqnPolicy.load(bundle, PAPER)
    result = evaluate_policy(policy, load_price_file(train_csv), PAPER)
    assert result.profit_usd == pytest.approx(
        read_manifest(bundle).evaluation["best_profit_usd"], abs=1e-9
    )


def test_adapter_decides_exactly_like_sb3_predict(bundle: Path) -> None:
    from stable_baselines3 import DQN

    policy = Sb3DqnPolicy.load(bundle, PAPER)
    model = DQN.load(bundle / "policy.zip", device="cpu")
    series = random_series(24 * 10, seed=11)
    rng = np.random.default_rng(0)
    for hour in range(48, len(series)):
        charge = float(rng.choice([0, 3.5, 5, 8.5, 10, 13.5]))
        obs = build_observation(PAPER.observation, series.prices_cents_per_kwh[:hour], charge)
        expected, _ = model.predict(obs, deterministic=True)
        decision = policy.decide(obs)
        assert int(decision.action) == int(expected)
        assert len(decision.q_values) == 3


def test_same_seed_same_agent(train_csv: Path, tmp_path: Path) -> None:
    curves = []
    for run in ("a", "b"):
        train(
            TrainConfig(
                prices=train_csv,
                out=tmp_path / run,
                steps=1200,
                eval_every=600,
                seed=5,
                progress=False,
            )
        )
        curves.append(
            [
                row.split(",")[1]
                for row in (tmp_path / run / "training_curve.csv").read_text().splitlines()[1:]
            ]
        )
    assert curves[0] == curves[1]


def _tampered(bundle: Path, tmp_path: Path) -> Path:
    copy = tmp_path / "copy"
    shutil.copytree(bundle, copy)
    return copy


def test_corrupted_zip_is_refused(bundle: Path, tmp_path: Path) -> None:
    copy = _tampered(bundle, tmp_path)
    data = bytearray((copy / "policy.zip").read_bytes())
    data[100] ^= 0xFF
    (copy / "policy.zip").write_bytes(bytes(data))
    with pytest.raises(ModelBundleError, match="sha256"):
        Sb3DqnPolicy.load(copy, PAPER)


@pytest.mark.parametrize(
    "edit,message",
    [
        (lambda m: m["observation"].update(version="v2"), "does not match profile"),
        (lambda m: m["battery"].update(capacity_kwh=10.0), "battery"),
        (lambda m: m.update(surprise=1), "not a valid manifest"),
        (lambda m: m.pop("policy_sha256"), "not a valid manifest"),
        (lambda m: m.update(schema=99), "schema 99"),
    ],
)
def test_mismatched_manifest_is_refused(bundle: Path, tmp_path: Path, edit, message: str) -> None:  # type: ignore[no-untyped-def]
    copy = _tampered(bundle, tmp_path)
    manifest = json.loads((copy / "manifest.json").read_text())
    edit(manifest)
    (copy / "manifest.json").write_text(json.dumps(manifest))
    with pytest.raises(ModelBundleError, match=message):
        Sb3DqnPolicy.load(copy, PAPER)


def test_truncated_zip_with_matching_sha_is_a_bundle_error(bundle: Path, tmp_path: Path) -> None:
    copy = _tampered(bundle, tmp_path)
    (copy / "policy.zip").write_bytes(b"PK\x03\x04 not really a zip")
    manifest = json.loads((copy / "manifest.json").read_text())
    manifest["policy_sha256"] = sha256_file(copy / "policy.zip")
    (copy / "manifest.json").write_text(json.dumps(manifest))
    with pytest.raises(ModelBundleError, match="could not be loaded"):
        Sb3DqnPolicy.load(copy, PAPER)


def test_evaluate_cli_writes_table_json_and_plots(
    bundle: Path, train_csv: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    other = tmp_path / "other.csv"
    save_price_file(other, random_series(24 * 9, seed=8))
    out_json, plots = tmp_path / "report.json", tmp_path / "plots"
    code = main(
        [
            "evaluate",
            "--prices",
            str(train_csv),
            str(other),
            "--models",
            str(bundle),
            "--json",
            str(out_json),
            "--markdown",
            str(tmp_path / "r.md"),
            "--plots",
            str(plots),
        ]
    )
    assert code == 0
    printed = capsys.readouterr().out
    assert "optimum (perfect foresight)" in printed and "persistence_mpc" in printed
    report = json.loads(out_json.read_text())
    own, cross = report["series"]
    names = {e["name"]: e for e in own["entries"]}
    assert set(names) == {"idle", "persistence_mpc", "median7_mpc", "threshold", "smoke"}
    assert names["smoke"]["trained_on_this_series"] and names["smoke"]["normalised_score"] == 1.0
    assert names["idle"]["profit_usd"] == 0.0
    for series in report["series"]:
        assert series["optimum_usd"] > 0
        for entry in series["entries"]:
            assert entry["profit_usd"] <= series["optimum_usd"] + 1e-9
            assert entry["pct_of_optimum"] == pytest.approx(
                100 * entry["profit_usd"] / series["optimum_usd"]
            )
    assert {e["name"]: e for e in cross["entries"]}["smoke"]["normalised_score"] is None
    for png in ("training_curves.png", "cross_test.png", "day.png"):
        assert (plots / png).read_bytes()[:4] == b"\x89PNG"


def test_evaluate_without_models_reports_optimum_and_baselines(
    train_csv: Path, tmp_path: Path
) -> None:
    out_json = tmp_path / "r.json"
    assert main(["evaluate", "--prices", str(train_csv), "--json", str(out_json)]) == 0
    (series,) = json.loads(out_json.read_text())["series"]
    assert [e["kind"] for e in series["entries"]] == ["baseline"] * 4


def test_cli_errors_are_one_line_and_exit_2(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    bad = tmp_path / "bad.csv"
    bad.write_text("when,what\n")
    assert main(["evaluate", "--prices", str(bad)]) == 2
    err = capsys.readouterr().err
    assert "rtp-battery: error:" in err and "header" in err
    assert main(["evaluate", "--prices", str(bad), "--models", str(tmp_path)]) == 2
