"""Conversions between the libraries' objects and the store's files: rig recordings to and from
MCAP channels and parquet tables (``rigio``), and records of other people's experiments
(CSV, .dat, .mat, parquet, MCAP) for ``identify --import`` (``records``)."""
