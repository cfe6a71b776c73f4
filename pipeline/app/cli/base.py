"""The typer app the verbs register on, the error mapping every verb runs under, and the small parsers."""

import functools

import typer
from rich.markup import escape
from typer.core import TyperCommand, TyperOption

from pipeline import __version__
from pipeline.errors import BadInput, MastaimError

from ..render import err

app = typer.Typer(add_completion=True, no_args_is_help=True,
                  help="mastaim: Mars rover mast pointing for the multispectral camera.")


def _version(value: bool):
    if value:
        print(f"mastaim {__version__}")
        raise typer.Exit(0)


@app.callback()
def _main(version: bool = typer.Option(False, "--version", callback=_version, is_eager=True,
                                       help="print the version and exit")):
    """mastaim: Mars rover mast pointing for the multispectral camera."""


def split_commas(params, args: list[str]) -> list[str]:
    """``--opt 1,2,3`` and ``--opt=1,2,3`` as ``--opt 1 2 3`` for the options taking several values."""
    multi = {o: p.nargs for p in params if isinstance(p, TyperOption) and p.nargs > 1 for o in p.opts}
    out, i = [], 0
    while i < len(args):
        name, eq, val = args[i].partition("=")
        tok = val if eq else (args[i + 1] if i + 1 < len(args) else "")
        parts = [p.strip() for p in tok.split(",")]
        if args[i] == "--":
            return out + args[i:]
        if name in multi and "," in tok and len(parts) == multi[name] and all(parts):
            out += [name, *parts]
            i += 1 if eq else 2
            continue
        out.append(args[i])
        i += 1
    return out


class Command(TyperCommand):
    """A verb: several-value options also take their values comma-separated (the convention)."""

    def parse_args(self, ctx, args):
        return super().parse_args(ctx, split_commas(self.params, args))


#: Longest error line printed (characters); messages clip huge values before this.
MAX_LINE = 600


def one_line(text: str) -> str:
    text = " ".join(str(text).split())
    return text if len(text) <= MAX_LINE else text[: MAX_LINE - 20] + f"... ({len(text)} chars)"


def cli_errors(fn):
    """Map mastaim errors to their exit code with a one-line reason on stderr.

    A write the system refused (full disk, size limit, read-only, permissions) is exit 2 naming the path.
    """
    from pipeline.files.outputs import OUTPUT_ERRNOS, OUTPUT_MESSAGES

    def fail(code: int, text: str, label: str = "error"):
        err.print(f"[bold red]{label}[/]: {escape(one_line(text))}", highlight=False, soft_wrap=True)
        raise typer.Exit(code) from None

    @functools.wraps(fn)
    def wrapper(*a, **kw):
        try:
            code = fn(*a, **kw)
        except typer.Exit:
            raise
        except MastaimError as exc:
            fail(exc.exit_code, str(exc))
        except KeyboardInterrupt:
            err.print("interrupted")
            raise typer.Exit(1) from None
        except OSError as exc:
            if exc.errno in OUTPUT_ERRNOS:
                fail(2, f"{exc.filename or 'the output'}: cannot write: {exc.strerror}")
            fail(1, f"{type(exc).__name__}: {exc}", "internal error")
        except Exception as exc:  # noqa: BLE001 - last resort, exit 1
            if any(m in str(exc) for m in OUTPUT_MESSAGES):
                fail(2, f"cannot write the output: {exc}")
            fail(1, f"{type(exc).__name__}: {exc}", "internal error")
        if code:  # a verb returns its exit code (render's outcomes: 3 when a target was refused)
            raise typer.Exit(code)

    return wrapper


def verb(name: str | None = None):
    """Register a command function as the verb ``name`` (default: the function's name), under cli_errors."""
    def register(fn):
        app.command(name, cls=Command)(cli_errors(fn))
        return fn

    return register


def parse_block(block: str | None) -> tuple[int, int] | None:
    """``--block ROWSxCOLS`` -> (rows, cols)."""
    if block is None:
        return None
    try:
        r, c = block.lower().split("x")
        return int(r), int(c)
    except ValueError:
        raise BadInput(f"{block!r} is not ROWSxCOLS (e.g. 2x3)", field="--block") from None
