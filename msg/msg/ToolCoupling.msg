# One streamed tool's virtual coupling: the device (the rig's pose), the simulated
# tool it pulls through a 6-DOF spring-damper, and what the device is sent.
string name
# Whether a device pose is held (false before the first pose and while retracted:
# the device is then sent no force).
bool has_device
# The device's last pose, in the scene's frame.
geometry_msgs/Pose device_pose
# The simulated tool's pose (the one the tissue touches).
geometry_msgs/Pose tool_pose
# Simulated tool minus device position (m), and the angle between them (rad).
geometry_msgs/Vector3 offset
float64 angle
# Force (N) and torque about the device's origin (N m) sent to the device, after the
# force, torque and force-rate limits.
geometry_msgs/Vector3 force
geometry_msgs/Vector3 torque
# The spring-damper's force before those limits (N).
geometry_msgs/Vector3 raw_force
# Whether a limit cut the output at this tick, and at how many ticks so far.
bool saturated
uint64 saturated_ticks
# The coupling's stiffness (N/m) and damping (N s/m).
float64 stiffness
float64 damping
# Passivity margins of the sampled coupling, b - K T / 2 - B (N s/m; N m s/rad for
# the angular one): positive means passive by Colgate and Schenkel's bound.
float64 passivity_margin
float64 angular_passivity_margin
