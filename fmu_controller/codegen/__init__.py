"""Offline generators of the controller's code (``python -m fmu_controller.codegen.native_law``)
and the command line that every generator of the project shares (``command.run``)."""
