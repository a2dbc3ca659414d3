"""The daemon: wiring the parts from the settings (parts.py) and running them (service.py).

The only place that knows about every adapter. `run`:

1. connects to the broker and waits (bounded, `schedule.startup_wait_s`) for the connection and
   the retained battery state *before* the first tick — a tick without them would idle the
   hour as `stale_battery_state`, and the first decision wins the hour;
2. starts the ticker (UTC cron with a start-up run, or the replay's simulated clock), tells
   systemd READY, and pings the watchdog while the ticker and the MQTT loop live;
3. on SIGHUP (`reload` event) re-resolves `policy.model_dir` (a retrain may have switched a
   symlink), verifies and loads the new bundle and swaps it in; a bundle that fails keeps the
   old one;
4. on SIGTERM (`stop`) aborts the ComEd request in flight, lets the tick finish, publishes
   `offline`, and returns 0.
"""

from controller.daemon.parts import Parts, build, served_profile
from controller.daemon.service import EXIT_PART_DIED, reload_policy, run

__all__ = ["EXIT_PART_DIED", "Parts", "build", "reload_policy", "run", "served_profile"]
