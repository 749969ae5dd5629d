"""Computations that join two libraries and need no store: validation metrics of closed-loop
runs against a spec (``metrics``), and the hybrid-versus-valve energy experiment of the seed
paper's section 3 (``energy``: runs the paper's PIDs on both rigs and tabulates the accounting)."""
