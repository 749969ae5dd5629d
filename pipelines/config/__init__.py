"""What a user writes: campaign TOML files (``campaign``), validation scenarios (``scenarios``), and
the declare-and-reject field machinery both are built on (``fields``: unknown keys and out-of-range
values are errors that name the field)."""
