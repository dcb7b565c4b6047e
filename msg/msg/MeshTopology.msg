# The mesh's connectivity, published once, transient-local (late joiners get it).
# Triangles and tetrahedra are flattened node indices (3 and 4 per element).
std_msgs/Header header
uint32 node_count
uint32[] surface_triangles
uint32[] tetrahedra
float32[] rest_positions
