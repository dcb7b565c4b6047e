# One decision of Palpate's loop that depends on the outside world (a streamed pose
# taken, a tool retracted for lack of poses, a reset, a pause, a parameter set), at the tick whose step
# it follows. Recorded with every session: replaying these events at their ticks
# reproduces the session's outputs bit for bit.
uint8 POSE=0
uint8 RETRACT=1
uint8 RESET=2
uint8 PAUSE=3
uint8 RESUME=4
uint8 PARAMETER=5

# Tick of the step that follows the event (the outputs of that step carry this tick).
uint64 tick
# One of the constants above.
uint8 kind
# Tool it concerns (empty for RESET, PAUSE and RESUME).
string tool
# For POSE: the pose as received, which the loop took at this tick.
geometry_msgs/PoseStamped pose
# For PARAMETER: the parameter set (a ROS 2 parameter name of the node) and its new value.
string parameter
float64 value
