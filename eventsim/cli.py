"""The ``eventsim`` command: a thin shell over the stages' library functions."""

import logging
import sys

import click

from eventsim.errors import USER_ERRORS
from eventsim.version import __version__

__all__ = ["main"]


class _Group(click.Group):
    """Turns a user's error (any of ``USER_ERRORS``: eventsim's or the world's) into one line on stderr and exit status 2."""

    def invoke(self, ctx: click.Context):
        try:
            return super().invoke(ctx)
        except USER_ERRORS as exc:
            click.echo(f"error: {exc}", err=True)
            sys.exit(2)


@click.group(cls=_Group)
@click.version_option(__version__, prog_name="eventsim")
@click.option("-v", "--verbose", is_flag=True, help="Log debug messages.")
def main(verbose: bool) -> None:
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
