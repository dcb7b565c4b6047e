# The virtual couplings of the coupled tools, published at the mesh rate.
std_msgs/Header header
uint64 tick
ToolCoupling[] tools
