"""Output and restart files: VTU/PVD time series, HDF5 checkpoints, atomic writes."""
