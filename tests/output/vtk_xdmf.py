"""Reading fields.xdmf with VTK's XDMF reader (ParaView's "Xdmf Reader"), for the tests."""


def read_xdmf(path, time: float):
    """(the file's time steps, the unstructured grid at `time`) as VTK's reader sees them."""
    import vtkmodules.vtkIOXdmf2 as vtk_xdmf   # a test dependency: never skipped
    from vtkmodules.vtkCommonExecutionModel import vtkStreamingDemandDrivenPipeline as sddp

    reader = vtk_xdmf.vtkXdmfReader()
    reader.SetFileName(str(path))
    reader.UpdateInformation()
    times = reader.GetOutputInformation(0).Get(sddp.TIME_STEPS())
    reader.UpdateTimeStep(time)
    return times, reader.GetOutputDataObject(0)
