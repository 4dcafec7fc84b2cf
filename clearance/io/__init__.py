"""Input/output of results files (HDF5).  :mod:`clearance.io.storage` is the only module of
the package that imports h5py."""

from __future__ import annotations
