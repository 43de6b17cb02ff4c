"""``python -m tolalloc``: the command line, as the ``tolalloc`` command."""

from tolalloc.cli import main

if __name__ == "__main__":
    main()
