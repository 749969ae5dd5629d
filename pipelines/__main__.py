"""``python -m workbench.pipelines`` is the ``workbench`` command."""

from workbench.pipelines.cli.app import main

main()
