"""The daemon: wiring the parts from the settings (parts.py: the only place that knows about
every adapter, through the registry) and running them — start-up, ticks, reloads on SIGHUP,
the clean stop on SIGTERM (service.py, whose docstring walks through `run`)."""

from controller.daemon.parts import Parts, build, served_profile
from controller.daemon.service import EXIT_PART_DIED, reload_policy, run

__all__ = ["EXIT_PART_DIED", "Parts", "build", "reload_policy", "run", "served_profile"]
