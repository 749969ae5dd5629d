"""Errors of the pipelines layer (campaign files, stage orchestration)."""


class PipelineError(RuntimeError):
    """A stage could not run: bad campaign file, missing input version, aborted upstream stage."""

    exit_code = 1


class CampaignError(PipelineError, ValueError):
    """A campaign or scenario file has an unknown key or an out-of-range value."""
