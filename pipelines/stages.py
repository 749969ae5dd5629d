"""The pipeline's stages as the store knows them: stage name -> version id prefix.

The store itself knows no stage names (an unregistered stage's ids start with the stage name); the
pipeline registers these short prefixes when it opens the store (``AppState.store``), which are
the prefixes its ids have always had. A store keeps the prefix its existing versions of a stage
have, so changing this table never changes an existing id.
"""

from __future__ import annotations

STAGE_PREFIXES: dict[str, str] = {
    "acquire": "acq",
    "identify": "idn",
    "design": "dsg",
    "validate": "val",
}
