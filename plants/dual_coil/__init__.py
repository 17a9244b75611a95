"""The dual-coil (macro–micro) flexure stage of seed 001 (CEDAPS).

:mod:`~plants.dual_coil.params` holds its parameters, :mod:`~plants.dual_coil.stage` the
plant :class:`~plants.dual_coil.stage.DualCoilStage` and its errors,
:mod:`~plants.dual_coil.control` the controllers and the loop-stability checks, and
:mod:`~plants.dual_coil.sim` the sampled closed-loop simulation.
"""
