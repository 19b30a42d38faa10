"""The robot: its description (Panda or FR3, one URDF text for Pinocchio and MuJoCo), its model
(Pinocchio), limits, state and per-cycle dynamics.

The lowest layer of qpwipe: everything else imports from here, nothing here imports the rest.
"""
