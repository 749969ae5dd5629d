"""The QFT studio: a local web application for shaping a loop by hand and browsing the store.

``app`` builds the FastAPI application (JSON endpoints listed in its OpenAPI schema, the page and
its static files, the token guard); ``problem`` the design problem the shaping view draws (bounds,
templates, the nominal plant) and controllers as lists of elements; ``jobs`` the long computations
(the loop-shaping search from the page's G) as background jobs with progress and cancel; ``server``
runs it on uvicorn
(``workbench studio``). The layer sits between the CLI and the stages: it calls the stages (the
dense check, saving a design) and never the CLI.
"""
