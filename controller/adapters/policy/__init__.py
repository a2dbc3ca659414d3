"""The trained policy: the safe bundle loader, its forward pass, and the Q-network classes."""
