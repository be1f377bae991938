"""``hybridloc`` command group and its error boundary.

Every :class:`~hybridloc_cli.errors.HybridlocError` (and any other unexpected exception) becomes one line
``Error: …`` on stderr and exit code 1; ``--debug`` shows the traceback instead. Commands live in their own
modules and are imported lazily so that ``hybridloc --help`` stays fast.
"""

from __future__ import annotations

import importlib
import logging
import sys

import click

from .. import __version__
from ..errors import HybridlocError
from .options import verbosity_to_level

# command name → "module:attribute" (explicit registry; imported only when the command is used)
COMMANDS: dict[str, str] = {
    "run": "hybridloc_cli.cli.run:run_cmd",
    "map": "hybridloc_cli.cli.map_cmd:map_group",
    "eval": "hybridloc_cli.cli.eval_cmd:eval_cmd",
    "simulate": "hybridloc_cli.cli.simulate_cmd:simulate_cmd",
    "simulate-indoor": "hybridloc_cli.cli.simulate_indoor_cmd:simulate_indoor_cmd",
    "show": "hybridloc_cli.cli.show_cmd:show_cmd",
    "reproduce": "hybridloc_cli.cli.reproduce_cmd:reproduce_cmd",
    "bench": "hybridloc_cli.cli.bench_cmd:bench_cmd",
    "sweep": "hybridloc_cli.cli.sweep_cmd:sweep_cmd",
}


class LazyGroup(click.Group):
    def list_commands(self, ctx):
        return sorted(set(super().list_commands(ctx)) | set(COMMANDS))

    def get_command(self, ctx, name):
        if name in COMMANDS:
            mod, attr = COMMANDS[name].split(":")
            try:
                module = importlib.import_module(mod)
            except ModuleNotFoundError as exc:
                if exc.name != mod:
                    raise
                logging.getLogger(__name__).debug("command %s is not installed (%s)", name, mod)
                return None
            return getattr(module, attr)
        return super().get_command(ctx, name)


@click.group(cls=LazyGroup, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="hybridloc")
@click.option("-v", "--verbose", count=True, help="More log output (repeatable).")
@click.option("-q", "--quiet", count=True, help="Less output; no progress bars.")
@click.option("--debug", is_flag=True, help="Show tracebacks of errors.")
@click.pass_context
def cli(ctx: click.Context, verbose: int, quiet: int, debug: bool) -> None:
    """Localization in building maps, evaluated frame by frame."""
    ctx.ensure_object(dict)
    ctx.obj.update(verbose=verbose, quiet=quiet > 0, debug=debug)
    logging.basicConfig(
        level=verbosity_to_level(verbose, quiet),
        format="%(levelname)s: %(message)s",
        stream=sys.stderr,
        force=True,
    )


def main(argv: list[str] | None = None) -> None:
    """Console-script entry point with the single error boundary."""
    args = sys.argv[1:] if argv is None else argv
    debug = "--debug" in args
    try:
        cli.main(args=args, prog_name="hybridloc", standalone_mode=False)
    except click.exceptions.Abort:
        click.echo("Aborted!", err=True)
        sys.exit(1)
    except click.exceptions.Exit as exc:
        sys.exit(exc.exit_code)
    except click.ClickException as exc:
        exc.show()
        sys.exit(exc.exit_code)
    except HybridlocError as exc:
        if debug:
            raise
        click.echo(f"Error: {exc}", err=True)
        sys.exit(1)
    except KeyboardInterrupt:
        click.echo("Error: interrupted", err=True)
        sys.exit(1)
    except Exception as exc:  # noqa: BLE001 - the one boundary that turns any failure into one line
        if debug:
            raise
        click.echo(f"Error: {type(exc).__name__}: {exc} (run with --debug for the traceback)", err=True)
        sys.exit(1)
