"""The stages: each resolves its inputs in the store, calls the libraries, and publishes one version.

``engine`` holds what every stage shares (the cache lookup, the draft, publishing, progress and the
code version of ``provenance``); ``acquire``, ``identify``, ``design``, ``validate`` and ``energy``
are the stages, ``run`` chains them for a campaign. Stages never import the CLI: progress callbacks
and the store are handed in."""
