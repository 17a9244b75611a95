"""The HPPA-like 6-DOF moving-magnet planar actuator (seed 000, section VI).

:mod:`~plants.maglev.planar.params` holds its data sheet (``shared/plant-parameters.md``
§3, tags kept), :mod:`~plants.maglev.planar.model` the pose-aware first-harmonic Γ (6 ×
84) on the physics shared with the linear actuator (:mod:`plants.maglev.first_harmonic`),
:mod:`~plants.maglev.planar.schedule` the 2-D raised-cosine coil schedule, and
:mod:`~plants.maglev.planar.actuator` the face :class:`PlanarMaglevActuator` that builds
:class:`allocator.Plan` objects for them.
"""
