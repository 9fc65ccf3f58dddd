"""One module per ``onboard`` command: ``NAME``, ``HELP``, ``add_arguments(parser)`` and
``run(args, out) -> exit status``. Nothing here builds the service by hand:
:mod:`onboard.app` does. The flags several commands share come from the parent
parsers of :mod:`onboard.commands.common`."""
