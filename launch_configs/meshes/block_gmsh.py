"""Regenerates block_gmsh.msh: the common block (0.1 x 0.05 x 0.05 m) meshed by
Gmsh's unstructured Delaunay mesher at a 5 mm target edge, the unstructured case of
the accuracy harness. Run: python3 -m pip install gmsh && python3 block_gmsh.py"""
import os
import gmsh

gmsh.initialize()
gmsh.option.setNumber("General.Terminal", 0)
gmsh.option.setNumber("Mesh.MeshSizeMin", 0.005)
gmsh.option.setNumber("Mesh.MeshSizeMax", 0.005)
gmsh.option.setNumber("Mesh.Algorithm3D", 1)  # Delaunay
gmsh.option.setNumber("Mesh.RandomSeed", 1)
gmsh.option.setNumber("Mesh.MshFileVersion", 4.1)
gmsh.model.add("block")
gmsh.model.occ.addBox(0, 0, 0, 0.1, 0.05, 0.05)
gmsh.model.occ.synchronize()
gmsh.model.addPhysicalGroup(3, [1], 1, "tissue")
gmsh.model.mesh.generate(3)
gmsh.model.mesh.optimize("Netgen")
gmsh.write(os.path.join(os.path.dirname(os.path.abspath(__file__)), "block_gmsh.msh"))
gmsh.finalize()
