"""Sample data in each source's real on-disk format, written with the real writer libraries (rosbags,
h5py, zarr, PyAV, pyarrow): what the demo ingests and the tests and benchmarks run on. Not imported
by any stage. Our own writers only show that we agree with ourselves; `../shared/real-data` holds
files other projects wrote."""
