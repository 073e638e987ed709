"""``python -m workbench.cli``: the command line (:func:`workbench.cli.main`)."""

from workbench.cli import main
from workbench.cli.process_exit import exit_process

if __name__ == "__main__":
    exit_process(main())
