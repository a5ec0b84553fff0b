"""The representation every layer shares (dataset, training, the pipeline, metrics, the demo).

``skeleton`` (SMPL joints, rest offsets, 30 fps, the 150-frame window), ``rotations``,
``kinematics`` (forward kinematics, metres, y-up), ``motion`` (the 151-d features and foot
contacts), ``easymocap`` (the release's camera-space SMPL fits and their conversion to the world),
``music`` (feature recipes, beats and bars), ``lyrics`` (timed lyrics I/O and alignment to frames),
``text_encoder`` (the lyrics encoder), ``foot_lock``, ``pops`` (the pop guard), ``beat_snap``
(re-timing a dance onto the beats), ``metrics``,
``io_utils`` (atomic writes). Nothing here imports from ``hub``, ``ingest`` or ``synth``.
"""
