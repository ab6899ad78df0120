"""Plants: what a controller half drives. The built-in 1-DOF devices (operator hand, walls) and the
contract every plant -- simulated, physics engine or hardware driver -- fulfils (base.py)."""
