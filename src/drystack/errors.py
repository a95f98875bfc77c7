"""The two kinds of trouble drystack reports to a user.

A :class:`DrystackError` is bad input or an impossible request; its message is one line that
names the file or value at fault, and the command line prints it without a traceback. A
:class:`DrystackWarning` is something drystack worked around (a mesh repaired, a hull used).
"""


class DrystackError(Exception):
    """Bad input or an impossible request, explained in one line."""


class DrystackWarning(UserWarning):
    """Something drystack worked around and the user should know about."""
