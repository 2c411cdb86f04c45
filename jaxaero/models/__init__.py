"""Plants as pure functions ``(x, u, params) -> xdot`` with validated parameter pytrees.

Submodules (each documents its state layout once, with named slices):

* :mod:`~jaxaero.models.sls` -- the quadrotor slung-load system: 16-state full model (2.14)/(2.17) with rod
  mass, rotor drag and disturbances, and the 10-state outer-loop model (4.11);
* :mod:`~jaxaero.models.quadrotor` -- the Chapter 6 rigid body (6.23) and its discretisation (6.24);
* :mod:`~jaxaero.models.rotors` -- rotor-level thrust, drag and rolling moment with wind (2.26)-(2.27),
  allocation (2.28), the PX4 mixer (2.29) and scaling (2.31);
* :mod:`~jaxaero.models.hexarotor` -- the fully actuated tilted hexarotor (2.18)-(2.25) with end effector
  and plane contact (5.99)-(5.108);
* :mod:`~jaxaero.models.manipulators` -- the Chapter 5 planar Cartesian robot and 2-DoF arm;
* :mod:`~jaxaero.models.rotations` -- Euler angles, the pendulum direction, quaternions;
* :mod:`~jaxaero.models.mjx` -- MuJoCo MJX multibody plants (imported on use: needs ``mujoco``).

The parameter classes are re-exported here.
"""

from jaxaero.models.hexarotor import HexarotorParams, Plane
from jaxaero.models.manipulators import ArmParams, CartesianLineParams
from jaxaero.models.quadrotor import QuadParams
from jaxaero.models.rotors import RotorParams
from jaxaero.models.sls import SLSParams

__all__ = ["SLSParams", "QuadParams", "RotorParams", "HexarotorParams", "Plane", "CartesianLineParams", "ArmParams"]
