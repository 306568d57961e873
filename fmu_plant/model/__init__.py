"""The Whipple bicycle itself: parameter sets (``params``), the nonlinear equations of motion
(``whipple``, on the generated code in ``generated/`` that ``codegen/`` derives) and their
linearisation (``linear``)."""
