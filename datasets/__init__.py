"""The versioned artefact store and its file formats (MCAP recordings, parquet tables, manifests).

>>> from workbench.datasets import Store
>>> store = Store("./workbench-data")                                  # doctest: +SKIP
>>> store.catalog()                                                    # doctest: +SKIP

Submodules load on first use (Scientific Python SPEC 1: ``lazy_loader`` with the
``__init__.pyi`` stub beside this file, which type checkers read)."""

import lazy_loader as _lazy

__getattr__, __dir__, __all__ = _lazy.attach_stub(__name__, __file__)
