# One tool's contact with the tissue.
string name
bool active
uint32 contact_points
float64 depth
geometry_msgs/Vector3 force
geometry_msgs/Vector3 torque
float64 max_force
