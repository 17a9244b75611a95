"""The 3-DOF moving-magnet linear actuator of seed 000.

:mod:`~plants.maglev.params` holds its parameters, :mod:`~plants.maglev.model` the
commutation model Γ(px, pz, θ) (an :class:`allocator.EffectivenessModel`; its schedules are
:class:`allocator.CommutationScheme`), :mod:`~plants.maglev.actuator` the actuator
:class:`~plants.maglev.actuator.LinearMaglevActuator`, a thin face that builds
:class:`allocator.Plan` objects for them; the "true" plant (finite array,
harmonics, tolerances) is in :mod:`~plants.maglev.true` and
:mod:`~plants.maglev.true_params`, and :mod:`~plants.maglev.dynamics`,
:mod:`~plants.maglev.control`, :mod:`~plants.maglev.calibration` and
:mod:`~plants.maglev.true_setpoints` serve the closed-loop studies.

The moving-magnet physics it shares with the HPPA-like 6-DOF planar actuator
(:mod:`plants.maglev.planar`) is :mod:`~plants.maglev.first_harmonic`.
"""
