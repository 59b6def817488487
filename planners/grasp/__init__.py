"""Contact-Field grasp synthesis (Lightning Grasp, seed-004) for CPU workers.

The pipeline, one module per stage: ``kinematics`` (batched FK/Jacobians of a hand), ``contact_field``
(the hand's per-patch Contact Field, cached by content hash), ``wrench`` (the FSWO/GSWO residual that scores
contact sets), and the synthesis stages built on them.
"""
