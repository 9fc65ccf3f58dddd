"""One module per ``onboard`` command: ``NAME``, ``HELP``, ``add_arguments(parser)`` and
``run(args, out) -> exit status``. Nothing here builds the service by hand:
:mod:`onboard.app` does. The flags several commands share come from the parent
parsers of :mod:`onboard.commands.common`.

A command module imports at its top what its parser needs (the standard library, the
configuration, the pure core); what its ``run`` needs — the service, the models, the
simulated world, a log reader, Zenoh — it imports in ``run``, lazily: the registry
(:mod:`onboard.cli`) imports every command module to build ``onboard --help``, and a
ground station's ``onboard gcs`` must not load onnxruntime, OpenCV and SciPy (0.5 s and
60 MB) for the commands it does not run. A test holds ``import onboard.cli`` to that."""
