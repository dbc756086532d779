"""Console commands and modules (MAVProxy's module pattern: a feature registers its commands and hooks).

A :class:`Command` is a name, a usage line, a one-line help, a handler and optional completions.
A :class:`ConsoleModule` registers its commands in :meth:`ConsoleModule.init` and may hook
:meth:`~ConsoleModule.on_snapshot` (each new fleet snapshot), :meth:`~ConsoleModule.on_event` (each new
event) and :meth:`~ConsoleModule.on_tick` (each console tick); a new feature is a new module, nothing
else changes.  :class:`UsageError` is bad input: the console prints its one line and the usage, and
sends nothing.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

from onboard.errors import UavfError

if TYPE_CHECKING:
    from groundstation.console.console import Console

__all__ = ["Command", "ConsoleModule", "Registry", "Reply", "UsageError", "Handler", "Completer"]


class UsageError(UavfError):
    """Bad console input: what is wrong (one line); the console adds the command's usage."""

    exit_status = 2


@dataclass
class Reply:
    """What a command says back: ``ok`` and lines of text; ``status`` for ``--cmd`` (0 ok, 1 refused, 2 bad input)."""

    ok: bool
    lines: list[str] = field(default_factory=list)
    status: int = 0
    quit: bool = False

    @classmethod
    def fine(cls, *lines: str) -> Reply:
        return cls(True, list(lines), 0)

    @classmethod
    def refused(cls, *lines: str) -> Reply:
        return cls(False, list(lines), 1)


Handler = Callable[["Console", list[str]], Reply]
#: (console, words typed so far after the command, the word being typed) -> candidates for that word
Completer = Callable[["Console", list[str], str], list[str]]


@dataclass(frozen=True)
class Command:
    """One console command.

    Attributes
    ----------
    name: the word typed (``obstacle``).
    usage: the usage line (``obstacle add rect X0 Y0 X1 Y1 | ...``).
    help: one line.
    handler: runs it (raises :class:`UsageError` on bad input).
    completer: candidates for the next word.
    fleet_wide: changes the flight of every UAV: the console asks for confirmation first
        (a command whose arguments name one UAV is not, see ``targets_one``).
    targets_one: ``(words) -> bool``: these arguments address one UAV only (no confirmation).
    """

    name: str
    usage: str
    help: str
    handler: Handler
    completer: Completer | None = None
    fleet_wide: bool = False
    targets_one: Callable[[Sequence[str]], bool] | None = None

    def needs_confirmation(self, words: Sequence[str]) -> bool:
        if not self.fleet_wide:
            return False
        return not (self.targets_one is not None and self.targets_one(words))


class Registry:
    """Commands by name."""

    def __init__(self) -> None:
        self._commands: dict[str, Command] = {}

    def add(self, command: Command) -> None:
        """Register ``command`` (ValueError if the name is taken: two modules must not shadow each other)."""
        if command.name in self._commands:
            raise ValueError(f"console command {command.name!r} registered twice")
        self._commands[command.name] = command

    def get(self, name: str) -> Command | None:
        return self._commands.get(name)

    def names(self) -> list[str]:
        return sorted(self._commands)

    def complete(self, console: Console, line: str) -> list[str]:
        """Completions of the last word of ``line`` (a command name, or the command's own candidates)."""
        words = line.split()
        typing_new = line.endswith(" ") or not line
        current = "" if typing_new else words[-1]
        done = words if typing_new else words[:-1]
        if not done:
            return [n for n in self.names() if n.startswith(current)]
        cmd = self._commands.get(done[0])
        if cmd is None or cmd.completer is None:
            return []
        return [c for c in cmd.completer(console, done[1:], current) if c.startswith(current)]


class ConsoleModule:
    """A console feature: registers commands in :meth:`init`; hooks do nothing unless overridden."""

    name = "module"

    def init(self, console: Console) -> None:
        """Register commands (``console.registry.add``) and keep what the hooks need."""

    def on_snapshot(self, console: Console, snapshot: dict[str, Any]) -> None:
        """A new fleet snapshot arrived (:func:`groundstation.operator.snapshot`)."""

    def on_event(self, console: Console, event: dict[str, Any]) -> None:
        """A new event (the ground's or the console's own)."""

    def on_tick(self, console: Console, now_s: float) -> None:
        """Every console tick (monotonic time, s)."""
