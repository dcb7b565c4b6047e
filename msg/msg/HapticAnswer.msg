# One answer of the haptic thread (`serve --haptic-rate`): the wrench it sent for
# one pose of a streamed tool, with what it computed it from, so that a replay can
# compute it again and compare.
# The pose's stamp, and the tool's name as frame (as in the wrench sent).
std_msgs/Header header
# Tick of the step whose local model answered (0: none yet, no force).
uint64 tick
# Age of that model when it answered (s): the simulated tool moves on with its last
# velocity for this long.
float64 tau
# The device's position from the pose (m), and its velocity (m/s): the backward
# difference to the tool's previous answered pose by their stamps (zero for the
# first, after a gap of 0.1 s or more, or for a stamp out of order).
geometry_msgs/Point position
geometry_msgs/Vector3 velocity
# The wrench sent (the haptic thread renders no torque).
geometry_msgs/Wrench wrench
