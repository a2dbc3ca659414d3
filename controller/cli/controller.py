"""`rtp-battery controller run | check-config | decide-once | discovery`: the live daemon, its
checks, and its Home Assistant announcement."""

from __future__ import annotations

import argparse
import contextlib
from pathlib import Path
from typing import TYPE_CHECKING

from controller.cli.arguments import (
    UsageError,
    finite_float,
    settings_from,
)
from controller.core.timestamps import format_iso_utc

if TYPE_CHECKING:
    from datetime import datetime

    from controller.cli.arguments import Subparsers
    from controller.core.cadence import Cadence
    from controller.core.decision import Decision
    from controller.settings import ControllerSettings

__all__ = ["add_controller"]


def add_controller(sub: Subparsers) -> None:
    """The `controller` command group's parser."""
    p = sub.add_parser(
        "controller",
        help="the live controller daemon",
        description="The controller: ComEd prices → observation → DQN policy → MQTT "
        "command, one step at a time at the served bundle's cadence (an hour, 5 or 15 minutes; "
        "the bundled default decides every 5 minutes). Settings come from --config FILE (TOML, or "
        "$RTP_BATTERY_CONFIG) and RTP_BATTERY_* environment variables; see "
        "deploy/controller.toml.example for every key.",
    )
    csub = p.add_subparsers(dest="controller_command", required=True)
    run = csub.add_parser("run", help="run the daemon (systemd: Type=notify)")
    check = csub.add_parser("check-config", help="validate and print the effective config")
    once = csub.add_parser(
        "decide-once",
        help="decide the current (or --now) step of the bundle's cadence, and print why",
        description="Decide one step (the hour, or the 5- or 15-minute step of a bundle that "
        "decides inside the hour, such as the bundled default) and print the decision as JSON "
        "(step, action, reason, model, prices used). Publishes the command unless "
        "--dry-run; a dry run needs no broker and writes no ledger row.",
    )
    discovery = csub.add_parser(
        "discovery",
        help="announce the controller to Home Assistant (MQTT discovery), or remove it",
        description="Publish Home Assistant's retained device config for this site "
        "(homeassistant/device/rtp_battery_<site>/config: the ComEd prices in USD/kWh, the "
        "action and its reason, the battery's charge, today's and this month's profit, the "
        "day-ahead price, the controller's availability), as the daemon does on every "
        "connect when [homeassistant] discovery = true. --remove publishes the empty "
        "retained payload that deletes the device; --print only prints what would be "
        "published and needs no broker.",
    )
    discovery_action = discovery.add_mutually_exclusive_group()
    discovery_action.add_argument(
        "--print", action="store_true", help="print the topics and payloads, publish nothing"
    )
    discovery_action.add_argument(
        "--remove", action="store_true", help="remove the device from Home Assistant"
    )
    for q in (run, check, once, discovery):
        q.add_argument("--config", type=Path, help="TOML config file ($RTP_BATTERY_CONFIG)")
    discovery.set_defaults(func=_cmd_discovery)
    once.add_argument("--now", help="ISO 8601 time with offset (default: now)")
    once.add_argument(
        "--charge-kwh",
        type=finite_float,
        help="battery charge to assume, in [0, the profile's capacity] (default: wait for "
        "…/battery/state)",
    )
    once.add_argument("--dry-run", action="store_true", help="publish nothing, need no broker")
    once.add_argument(
        "--wait-state-s",
        type=finite_float,
        default=5.0,
        help="how long to wait for the battery state (default 5 s)",
    )
    run.set_defaults(func=_cmd_controller_run)
    check.set_defaults(func=_cmd_check_config)
    once.set_defaults(func=_cmd_decide_once)


def _cmd_controller_run(args: argparse.Namespace) -> int:
    import signal
    import threading

    from controller.daemon import run

    settings = settings_from(args)
    stop, reload = threading.Event(), threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    signal.signal(signal.SIGHUP, lambda *_: reload.set())  # systemctl reload: a new bundle
    return run(settings, stop, reload)


def _cmd_check_config(args: argparse.Namespace) -> int:
    import json

    from controller.core.profiles import get_profile
    from controller.daemon import served_profile
    from controller.errors import ModelBundleError
    from controller.model.loader import Sb3DqnPolicy
    from controller.stores.state_dir import check_state_dir

    settings = settings_from(args)
    print(json.dumps(settings.masked(), indent=2))
    existed = settings.state_dir.exists()
    check_state_dir(settings.state_dir)
    if existed:
        print(f"state dir {settings.state_dir}: ok (a writable directory)")
    else:
        print(
            f"state dir {settings.state_dir}: missing (`controller run` creates it at start, "
            "or systemd's StateDirectory= does; this user could create it)"
        )
    bundle = settings.policy.checked_model_dir()
    profile = served_profile(settings)
    try:
        policy = Sb3DqnPolicy.load(bundle, profile)
    except ModelBundleError as error:
        raise ModelBundleError(f"policy.model_dir: {error}") from None
    manifest = policy.manifest
    assert manifest is not None
    print(
        f"model bundle {bundle}: ok ({manifest.name}, profile {manifest.profile}, network "
        f"{manifest.resolved_network(get_profile(manifest.profile)).kind}, sha256 "
        f"{manifest.policy_sha256[:12]}…, weights loaded)"
    )
    said = "as [schedule] cadence says" if settings.schedule.cadence else "the bundle's"
    print(f"cadence: {profile.cadence} ({said})")
    return 0


def _cmd_decide_once(args: argparse.Namespace) -> int:
    from datetime import UTC, datetime

    settings = settings_from(args)
    now = (
        datetime.now(UTC)
        if args.now is None
        else datetime.fromisoformat(args.now.replace("Z", "+00:00"))
    )
    if now.tzinfo is None:
        raise ValueError("--now needs a UTC offset, e.g. 2025-06-01T17:02:00Z")
    if args.dry_run:
        return _dry_run(args, settings, now)
    from controller.stores.instance_lock import acquire_instance_lock

    with acquire_instance_lock(settings.state_dir):  # never beside a running daemon
        return _decide_once(args, settings, now)


DISPLAY_DECIMALS = 4
"""decide-once rounds its floats for reading (2.675, not 2.6750000000000003); the ledger and
`…/controller/decision` keep them exact."""


def _dry_run(args: argparse.Namespace, settings: ControllerSettings, now: datetime) -> int:
    """Decide on a temporary copy of the state dir's caches (stores/dry_run_copy.py), so a
    dry run only reads the state dir: it works where it may not write, and never changes
    the daemon's files."""
    import tempfile

    from controller.stores.dry_run_copy import copy_for_dry_run

    with tempfile.TemporaryDirectory(prefix="rtp-battery-dry-run-") as scratch:
        copy_for_dry_run(settings.state_dir, Path(scratch))
        copied = settings.model_copy(update={"state_dir": Path(scratch)})
        return _decide_once(args, copied, now)


def _decide_once(args: argparse.Namespace, settings: ControllerSettings, now: datetime) -> int:
    import json

    from controller.app.publisher import decision_record
    from controller.core.profiles import get_profile
    from controller.daemon import build
    from controller.registry import print_rules

    profile = get_profile(settings.policy.resolved_profile())
    capacity_kwh = profile.battery.capacity_kwh
    if args.charge_kwh is not None and not 0 <= args.charge_kwh <= capacity_kwh:
        raise UsageError(
            f"--charge-kwh {args.charge_kwh}: must lie in [0, {capacity_kwh}] (the capacity of "
            f"profile {profile.name!r})"
        )
    parts = build(
        settings,
        with_bus=not args.dry_run,
        decide_by_s=0,
        ledger_path=Path(":memory:") if args.dry_run else None,
        one_off=True,
    )
    try:
        if parts.session is not None and parts.link is not None:
            parts.session.start()
            if args.charge_kwh is None:
                parts.link.wait_ready(args.wait_state_s)
            else:
                parts.session.connected.wait(args.wait_state_s)
        result = parts.tick(now, print_rules(settings).tick_deadline_s, args.charge_kwh)
        record: dict[str, object]
        if result.decision is None:  # not expected with a decide-by of 0; never a crash
            step = format_iso_utc(parts.loop.step_start_utc(now))
            record = {"hour_start_utc": step, "pending": True, "detail": result.pending_detail}
        else:
            sent = parts.ledger.effective(result.decision.hour_start_utc)  # the owner's, if forced
            record = decision_record(sent or result.decision)
            if args.dry_run:
                record |= _daemon_would_wait(settings, parts.loop.cadence, sent or result.decision)
        record |= {"published": result.published, "new": result.new}
        slots = parts.loop.cadence.decides_inside_the_hour
        print(json.dumps(display_record(record, slots), indent=2))
    finally:
        if parts.session is not None:
            parts.session.stop()
        parts.close()
    return 0


def _daemon_would_wait(
    settings: ControllerSettings, cadence: Cadence, decision: Decision
) -> dict[str, object]:
    """What a dry run adds to a guardrail idle the daemon would not take yet: it would be
    pending, retried until the step's decide-by, and only then the step's idle."""
    from controller.core.guardrails import GUARDRAIL_REASONS

    decide_by_utc = decision.hour_start_utc + settings.schedule.decide_by_s(cadence)
    if decision.reason not in GUARDRAIL_REASONS or decision.decided_at_utc >= decide_by_utc:
        return {}
    return {"pending": True, "retry_until_utc": format_iso_utc(decide_by_utc)}


def display_record(record: dict[str, object], slot: bool) -> dict[str, object]:
    """decide-once's record as printed: the step's start named for what it is (`slot_start_utc`
    for a 5-minute slot) and its floats rounded to `DISPLAY_DECIMALS`."""
    return {
        ("slot_start_utc" if slot and key == "hour_start_utc" else key): _rounded(value)
        for key, value in record.items()
    }


def _rounded(value: object) -> object:
    if isinstance(value, float):
        return round(value, DISPLAY_DECIMALS)
    if isinstance(value, list):
        return [_rounded(item) for item in value]
    return value


def _cmd_discovery(args: argparse.Namespace) -> int:
    import json

    from controller.registry import home_assistant_discovery, serves_home
    from controller.wire.topics import Topics, make_client

    settings = settings_from(args)
    topics = Topics(settings.topic_prefix)
    discovery = home_assistant_discovery(settings.site_id, topics, serves_home(settings))
    payload = "" if args.remove else discovery.payload
    if args.print:
        print(f"{discovery.topic} (retained, QoS 1):")
        print(json.dumps(json.loads(discovery.payload), indent=2))
        print(
            f"{topics.status} (retained, QoS 1, after every tick): the status JSON its "
            "entities read (controller/app/status.py)"
        )
        print(
            f"{topics.mode} (retained, QoS 1, on connect and on every change): the owner's "
            "mode in force, which the select shows (messages.ModeState)"
        )
        print(f"subscribes to {discovery.birth_topic}: 'online' → the config again")
        print(f"subscribes to {topics.mode_set}: the select's choice (a bare mode name)")
        return 0
    client = make_client(settings.mqtt, f"rtp-battery-discovery-{settings.site_id}", None)
    refused: list[str] = []
    client.on_connect = lambda c, u, f, reason, p: (
        refused.append(str(reason)) if reason.is_failure else None
    )
    client.connect(settings.mqtt.host, settings.mqtt.port, keepalive=settings.mqtt.keepalive_s)
    client.loop_start()
    try:
        info = client.publish(discovery.topic, payload, qos=1, retain=True)
        with contextlib.suppress(RuntimeError, ValueError):
            info.wait_for_publish(10)
        if refused:
            raise ConnectionError(
                f"the broker at {settings.mqtt.host}:{settings.mqtt.port} refused the login "
                f"({refused[0]}): give the controller account's mqtt.username/password, e.g. "
                "`set -a; . /etc/rtp-battery/controller.env; set +a` first"
            )
        if not info.is_published():
            raise ConnectionError(
                f"the broker at {settings.mqtt.host}:{settings.mqtt.port} did not acknowledge "
                f"{discovery.topic}; check the broker and the controller account's ACL"
            )
    finally:
        client.disconnect()
        client.loop_stop()
    print(f"{'removed' if args.remove else 'published'} {discovery.topic}")
    return 0
