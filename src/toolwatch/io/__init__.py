"""Reading DAQ recordings: one reader per file format, one :func:`read` for all.

A recording is two vibration signals sampled together: the input ``u`` (spindle
accelerometer) and the output ``y`` (workpiece supporting base). :func:`read` picks the
reader from the file extension, each reader uses the format's own library, and the
returned :class:`Recording` reads samples lazily, so hour-long files are cut into
snapshots in bounded memory.

Reading
-------
read               -- open a recording and choose its input and output channels
describe           -- per-channel statistics of every channel of a file (``toolwatch info``)
supported_formats  -- file extensions and the formats they are read as

Containers
----------
Recording          -- two channels of one file: ``fs``, ``data(start, stop)``, ``segments``
Segment            -- one snapshot: ``u``, ``y``, ``fs``, ``index``, ``start``, ``metadata``
FileSummary        -- result of :func:`describe`
ChannelSummary     -- one channel's statistics in a :class:`FileSummary`

Formats (see docs/formats.md)
-----------------------------
.tdms              -- NI TDMS via npTDMS: ``group/channel``, fs from ``wf_increment``
.mat               -- MATLAB v4-v7 via scipy.io.loadmat, v7.3 via h5py (detected)
.h5 .hdf5 .hdf     -- HDF5 via h5py: dataset paths, fs from attributes
.wav .flac         -- soundfile: channels by index, fs from the file
.csv .tsv          -- pandas: header names, fs from a time column or ``# fs:`` line
.npy .npz          -- NumPy: memory-mapped .npy (fs given), named arrays in .npz
.mf4 .mdf          -- ASAM MDF 4/3 via asammdf: channel names, fs from the master channel

Every reader refuses a damaged file with one :class:`~toolwatch.FileFormatError` line;
the parsers that can crash or hang on hostile input (scipy's MAT v5, h5py, asammdf) run
first in a child process with a time and memory limit (``toolwatch.io._guard``).
"""

from toolwatch.io._info import ChannelSummary, FileSummary, describe
from toolwatch.io._read import read, supported_formats
from toolwatch.io._recording import Recording, Segment

__all__ = [
    "ChannelSummary",
    "FileSummary",
    "Recording",
    "Segment",
    "describe",
    "read",
    "supported_formats",
]
