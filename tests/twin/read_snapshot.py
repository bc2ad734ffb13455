#!/usr/bin/env python3
"""Opens a silotwin snapshot with VTK's own readers and prints what they see, one `key value` a line.
usage: read_snapshot.py SNAPSHOT.h5 [RUN.xdmf]
vtkHDFReader (VTK, here python3-paraview's) reads the VTKHDF grid; the XDMF is read with ParaView's Xdmf3 reader
when python3-paraview is installed (else `xdmf unavailable`)."""
import sys
from vtkmodules.vtkIOHDF import vtkHDFReader

r = vtkHDFReader()
r.SetFileName(sys.argv[1])
r.Update()
grid = r.GetOutput()
pd = grid.GetPointData()
print("hdf_points", grid.GetNumberOfPoints())
print("hdf_cells", grid.GetNumberOfCells())
print("hdf_point2_z", grid.GetPoint(2)[2])
print("hdf_velocity2_z", pd.GetArray("velocity").GetTuple3(2)[2])
print("hdf_radius1", pd.GetArray("radius").GetValue(1))
print("hdf_contacts3", pd.GetArray("contacts").GetValue(3))

if len(sys.argv) > 2:
    try:
        from paraview.vtk.vtkIOXdmf3 import vtkXdmf3Reader  # python3-paraview
    except Exception:
        vtkXdmf3Reader = None
    if vtkXdmf3Reader is None:
        print("xdmf unavailable")
    else:
        x = vtkXdmf3Reader()
        x.SetFileName(sys.argv[2])
        x.UpdateInformation()
        info = x.GetOutputInformation(0)
        from vtkmodules.vtkCommonExecutionModel import vtkStreamingDemandDrivenPipeline as sddp
        times = info.Get(sddp.TIME_STEPS()) or []
        print("xdmf_times", len(times))
        x.UpdateTimeStep(times[0])  # the first snapshot: grains and piston blocks
        out = x.GetOutputDataObject(0)
        # multiblock: one block per spatial grid (grains, piston)
        blocks = [out.GetBlock(i) for i in range(out.GetNumberOfBlocks())]
        g = blocks[0]
        print("xdmf_points", g.GetNumberOfPoints())
        print("xdmf_cells", g.GetNumberOfCells())
        print("xdmf_velocity2_z", g.GetPointData().GetArray("velocity").GetTuple3(2)[2])
        if len(blocks) > 1:
            print("xdmf_piston_points", blocks[1].GetNumberOfPoints())
            print("xdmf_piston_z", blocks[1].GetPoint(0)[2])
