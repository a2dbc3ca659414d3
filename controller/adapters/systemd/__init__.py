"""systemd notify protocol (READY, WATCHDOG, RELOADING, STOPPING)."""
