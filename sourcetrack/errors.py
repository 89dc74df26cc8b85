"""Errors that reach the user as one line and exit code 2."""

from __future__ import annotations


class InputError(Exception):
    """Bad user input: a file, a field or an argument. Rendered as one line, exit code 2."""

    exit_code = 2

    def __init__(self, message: str, *, path: str | None = None, field: str | None = None):
        self.message = message
        self.path = path
        self.field = field
        where = ""
        if path:
            where = f"{path}"
            if field:
                where += f": {field}"
            where += ": "
        elif field:
            where = f"{field}: "
        super().__init__(f"{where}{message}")

    def __reduce__(self):
        # Pickled as its parts (a report worker's error reaches the main process the same).
        return (_input_error, (type(self), self.message, self.path, self.field))


def _input_error(cls: type[InputError], message: str, path: str | None,
                 field: str | None) -> InputError:
    return cls(message, path=path, field=field)


class WorkError(Exception):
    """Work that failed through no fault of the input (an external solver's run): rendered as
    one line, exit code 1."""

    exit_code = 1


def renamed(exc: InputError, names: dict[str, tuple[str | None, str]]) -> InputError:
    """The same error with its field renamed by the caller: ``names`` maps a domain field to
    (path, field) as the user wrote it (a CLI flag, or the scenario field it came from)."""
    if exc.field not in names:
        return exc
    path, field = names[exc.field]
    return InputError(exc.message, path=path, field=field)


def cut(text: str, limit: int = 80) -> str:
    """``text`` cut to ``limit`` characters: an error line never repeats megabytes of input."""
    return text if len(text) <= limit else text[: limit - 15] + f"... ({len(text)} chars)"


def echoed(value: object, limit: int = 80) -> str:
    """An input value as an error line quotes it: its repr, cut; a string's length is its own
    (the quotes the repr adds are not counted)."""
    text = repr(value)
    if len(text) <= limit:
        return text
    size = len(value) if isinstance(value, str) else len(text)
    return text[: limit - 15] + f"... ({size} chars)"
