"""The self-contained HTML report of a version and its lineage (``build``), written with the small
HTML writer in ``html`` (sections, tables, embedded figures)."""
