"""Training: the Gymnasium env, the SB3 trainer (paper protocol), the fast trainer, named
agents and policy roll-outs."""
