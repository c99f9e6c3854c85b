"""The ``eventsim`` command: a thin shell over the stages' library functions."""

import logging
import sys

import click

from eventsim.errors import USER_ERRORS, os_error_message
from eventsim.version import __version__

__all__ = ["main", "error_lines"]

# Exit statuses: a problem the user can fix (click's own usage errors use 2 as well), and a bug.
EXIT_USER = 2
EXIT_BUG = 1


def error_lines(exc: Exception) -> tuple[int, list[str]]:
    """The exit status and the lines (one for most errors) that report ``exc`` without a traceback.

    A user's error (``USER_ERRORS``) and an ``OSError`` (a full disk, a read-only or vanished
    folder) are the user's to fix; anything else is a bug in eventsim, reported as one.
    """
    if isinstance(exc, USER_ERRORS):
        return EXIT_USER, str(exc).splitlines() or [type(exc).__name__]
    if isinstance(exc, OSError):
        return EXIT_USER, [os_error_message(exc)]
    if isinstance(exc, MemoryError):
        return EXIT_USER, ["out of memory: use fewer --workers or a smaller --resolution, or free memory, and rerun"]
    return EXIT_BUG, [f"internal error ({type(exc).__name__}: {exc}); this is a bug in eventsim: "
                      "rerun with `eventsim --debug ...` to see the traceback, and report it"]


class _Group(click.Group):
    """Reports every error in one line on stderr (``--debug``: the traceback); click's own errors stay click's."""

    def invoke(self, ctx: click.Context):
        try:
            return super().invoke(ctx)
        except (click.ClickException, click.exceptions.Exit, click.exceptions.Abort):
            raise
        except Exception as exc:
            if ctx.params.get("debug"):
                raise
            status, lines = error_lines(exc)
            for line in lines:
                click.echo(f"error: {line}", err=True)
            sys.exit(status)


@click.group(cls=_Group)
@click.version_option(__version__, prog_name="eventsim")
@click.option("-v", "--verbose", is_flag=True, help="Log debug messages.")
@click.option("--debug", is_flag=True, help="Show the traceback of an error instead of its one-line message.")
def main(verbose: bool, debug: bool) -> None:
    """Generate an EventScape-like synthetic event-camera dataset with MuJoCo."""
    # Our own messages at INFO; libraries (PyOpenGL, numba, zarr) only from WARNING up.
    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    logging.getLogger("eventsim").setLevel(logging.DEBUG if verbose else logging.INFO)


def _register() -> None:
    from eventsim.render.command import render

    main.add_command(render)
    from eventsim.convert.command import convert

    main.add_command(convert)
    from eventsim.tools.commands import export, info, validate, view

    for command in (info, validate, export, view):
        main.add_command(command)


_register()


if __name__ == "__main__":
    main()
