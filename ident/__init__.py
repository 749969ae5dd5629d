"""Identification: P2 process models with calibrated uncertainty, FRF, several experiments, the family.

Pure library: arrays, frozen dataclasses and ``control.TransferFunction`` in and out; no file
I/O, no printing. Naming: ``t1_s <= t2_s`` (T1 the fast pole, T2 the slow one). pandas is
imported only inside :meth:`Family.models_table` / :meth:`Family.frf_table`.

Submodules load on first use (Scientific Python SPEC 1: ``lazy_loader`` with the
``__init__.pyi`` stub beside this file, which type checkers read)."""

import lazy_loader as _lazy

__getattr__, __dir__, __all__ = _lazy.attach_stub(__name__, __file__)
