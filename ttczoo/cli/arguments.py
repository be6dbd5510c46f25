"""The tools' jsonargparse command lines, with a bad argument as one ``error:`` line (exit 2).

jsonargparse's own handler prints the whole usage block before the one line that matters; here
the parser raises instead and the error becomes a :class:`~ttczoo.cli.errors.UserError` naming
the option and the value, with ``--help`` as the hint.
"""

from __future__ import annotations

import argparse
from typing import Any

from jsonargparse import CLI

from ttczoo.cli.data_errors import one_line
from ttczoo.cli.errors import USAGE, UserError

__all__ = ["run_cli"]


def run_cli(components: Any, args: list[str], *, prog: str, **kwargs: Any) -> Any:
    """``jsonargparse.CLI(components, args=args, prog=prog, **kwargs)``; a parse error raises
    :class:`UserError` (exit 2) instead of printing the usage."""
    try:
        return CLI(components, args=args, prog=prog, exit_on_error=False, **kwargs)
    except argparse.ArgumentError as e:
        raise UserError(
            f"{prog}: {one_line(e)}", hint=f"{prog} --help lists the options", code=USAGE
        ) from None
