"""Starting a child process that Ctrl-C reaches, however the test run itself was started."""

import signal


def default_sigint() -> None:
    """A ``preexec_fn``: SIGINT back to its default in the child. A shell's background job (and so a
    test run from one) ignores SIGINT, and a child inherits that; Python turns SIGINT into
    KeyboardInterrupt only when it starts with the default."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)
