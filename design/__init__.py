"""QFT design engine: specs, plant families, templates, exact bounds, automatic loop shaping,
prefilter, verification over the family, discretisation with anti-windup, step metrics.

SI inside: plants in N per duty, controllers in duty per N, prefilters unit-free. The paper's
force unit (10 N) is converted only in :mod:`workbench.design.paper`.

Names load on first use (Scientific Python SPEC 1, ``lazy_loader``): importing
``workbench.design.paper`` or one name does not pay for control, scipy.signal and the numba
kernels of every other module. The public names are listed once, in ``__init__.pyi``, which
type checkers read as this module's interface. Modules that implement one function are private
(``_bounds``, ``_check``, ``_templates``, ``_loopshape``, ``_prefilter``), so the names
``bounds``, ``check``, ... are always the functions.
"""

import lazy_loader as lazy

__getattr__, __dir__, __all__ = lazy.attach_stub(__name__, __file__)
