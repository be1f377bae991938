"""``python -m hybridloc_cli …``: the same command line as the ``hybridloc`` script."""

from .cli.main import main

if __name__ == "__main__":
    main()
