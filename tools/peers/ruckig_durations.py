"""Time-optimal durations from PyPI's ruckig (the official library), for nerve's generator
test (crates/motion/tests/ruckig_reference.rs).

Reads one problem per line on stdin: `dofs interface p0... v0... a0... pf... vf... af...
vmax... amax... jmax...` (interface 0: position, time-synchronised, the generator's moves;
1: velocity to rest, each axis on its own, its stops) and prints one duration per line, or
`error <result>` where ruckig finds none.
"""
import sys

from ruckig import ControlInterface, InputParameter, Result, Ruckig, Synchronization, Trajectory

for line in sys.stdin:
    fields = line.split()
    if not fields:
        continue
    n, interface = int(fields[0]), int(fields[1])
    x = [float(v) for v in fields[2:]]
    part = lambda k: x[k * n:(k + 1) * n]
    inp = InputParameter(n)
    inp.current_position, inp.current_velocity, inp.current_acceleration = part(0), part(1), part(2)
    inp.target_position, inp.target_velocity, inp.target_acceleration = part(3), part(4), part(5)
    inp.max_velocity, inp.max_acceleration, inp.max_jerk = part(6), part(7), part(8)
    if interface == 1:
        inp.control_interface = ControlInterface.Velocity
        inp.synchronization = Synchronization.No
    else:
        inp.control_interface = ControlInterface.Position
        inp.synchronization = Synchronization.Time
    trajectory = Trajectory(n)
    try:
        result = Ruckig(n).calculate(inp, trajectory)
    except Exception as e:  # ruckig.RuckigError: refused input
        result = str(e).strip().replace("\n", " ")
    if result in (Result.Working, Result.Finished):
        print(repr(trajectory.duration))
    else:
        print(f"error {result}")
