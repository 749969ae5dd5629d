"""``python -m workbench.pipelines`` is the ``workbench`` command."""

from workbench.pipelines.cli import main

main()
