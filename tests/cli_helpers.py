"""Running the CLI in-process from a test."""

from __future__ import annotations

from hybridloc_cli.cli.main import main


def run_cli(capsys, *args) -> tuple[int, str, str]:
    """``hybridloc ARGS`` in this process: (exit code, stdout, stderr)."""
    code = 0
    try:
        main([str(a) for a in args])
    except SystemExit as exc:
        code = exc.code
    out = capsys.readouterr()
    return code, out.out, out.err
