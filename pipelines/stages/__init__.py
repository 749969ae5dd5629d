"""The stages: each resolves its inputs in the store, calls the libraries, and publishes one version.

``engine`` holds what every stage shares (the cache lookup, the draft, publishing, progress and the
code version of ``provenance``); ``acquire``, ``identify``, ``design``, ``validate`` and ``energy``
are the stages, ``run`` chains them for a campaign. Stages never import the CLI: progress callbacks
and the store are handed in."""

#: The pipeline's stages as the store knows them: stage name -> version id prefix. The store itself
#: knows no stage names (an unregistered stage's ids start with the stage name); the pipeline
#: registers these short prefixes when it opens the store (``AppState.store``), the prefixes its ids
#: have always had. A store keeps the prefix its existing versions of a stage have, so changing this
#: table never changes an existing id.
STAGE_PREFIXES: dict[str, str] = {
    "acquire": "acq",
    "identify": "idn",
    "identify_import": "imp",
    "design": "dsg",
    "validate": "val",
    "sweep": "swp",
}
