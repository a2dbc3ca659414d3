"""The step loop's parts, on the ports (ports.py) around the pure core: the loop and its
cadences, the price refresher, the accountant, the owner's mode, the storage guard, the status
and the report, the scheduler. See docs/ARCHITECTURE.md."""
