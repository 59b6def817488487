"""User mistakes end in one clear line; internal faults keep their traceback."""


class UserError(Exception):
    """A mistake the user can fix (bad path, unknown id, malformed file, unreachable cluster).

    The CLI prints ``error: <message>`` and exits with status 2, without a traceback.
    """
