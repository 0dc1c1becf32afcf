"""Compiled (numba) versions of the closed-chain model, plant and controllers."""
