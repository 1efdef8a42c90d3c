"""``python -m spmctl``: the same command line as the ``spmctl`` script."""

from spmctl.cli import main

if __name__ == "__main__":
    main()
