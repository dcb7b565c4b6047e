# The contact state of every tool, published at the mesh rate.
std_msgs/Header header
uint64 tick
ToolContact[] tools
