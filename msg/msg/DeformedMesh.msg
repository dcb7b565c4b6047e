# Current node positions of the simulated tissue, published at the mesh rate.
# Node i is at (positions[3i], positions[3i+1], positions[3i+2]), in metres, in the
# frame of header.frame_id. Node numbering is that of MeshTopology.
std_msgs/Header header
uint64 tick
float32[] positions
