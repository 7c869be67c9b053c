"""The exceptions a user of fcservice can cause, all deriving from builtins."""


class UserError(ValueError):
    """A mistake in what the user asked for (a bad option, file or name).

    The command line prints its message on one line and exits 2; no traceback.
    """
