"""Matplotlib figures of each stage's results (``design``, ``ident``, ``validate``, ``energy``).

Figures take result objects and return a ``matplotlib.figure.Figure``; nothing here computes a
result or touches the store."""
