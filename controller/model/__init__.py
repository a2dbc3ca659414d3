"""The trained policy, shared by the trainer, the simulated world and the daemon: the one bundle
reader/writer/verifier (bundle.py), the safe loader and its forward pass (loader.py), and the
plan-hint Q-network (plan_hint.py). See docs/ARCHITECTURE.md."""
