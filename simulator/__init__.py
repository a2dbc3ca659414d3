"""The simulator side: the simulated world (world/), training (training/), evaluation
(evaluation/) and faults with their harnesses (faults/). See docs/ARCHITECTURE.md."""
