"""Batch feature extraction: many recordings -> one Parquet feature table per feature set.

Each recording is read lazily (:func:`toolwatch.io.read`) and cut into snapshots (those
of ``Recording.segments``); every snapshot is read once, in a worker of an executor
(:mod:`toolwatch.parallel`: serial, local processes or a Dask cluster), and goes through
one or several feature extractors there; the results are written as
:func:`toolwatch.features.write_features` rows in input order, one table per feature
set. The same rows come out whichever executor ran them.

Resumable: finished rows are written every ``flush_every`` segments to part files in
``<output>.parts/`` and merged into ``output`` at the end; a rerun with the same
configuration skips every (file, segment) already present with status ``"ok"``, so an
interruption loses at most the work in flight. Failures are rows too: a file that cannot
be read gets one row with ``segment`` null and the reason in ``error``; a snapshot that
fails validation or extraction gets its row with ``status="error"``, NaN features and the
reason, and the batch goes on. What an extractor warns about on a segment (e.g. a
NOFRF whose Volterra series does not converge) is caught and kept in the row's
``warnings`` column, then summarised once per kind instead of shown once per segment.

Functions
---------
extract_features   -- run a batch (one or several feature sets), return its summary
ExtractionSummary  -- counts, failures, warnings and timing of one run
warning_summary    -- one line per warning category of a table's ``warnings`` column
make_extractor     -- the extractor of a feature-set name ("nofrf", "stats")
make_executor      -- local processes, a Dask scheduler or a local Dask cluster
channel_properties -- the two channels' file properties and units, as extractors take them

Configuration
-------------
ExtractConfig          -- every choice of an extraction; the same from flags, TOML and Python
config_from_cli        -- a command's configuration: its --config file, then its flags
load_config            -- an ExtractConfig from a TOML file (docs/extract.md)
extractor_from_mapping -- an extractor from a dict of ExtractConfig keys or a stored config
model_rate_for         -- the default model rate of a recording's sampling rate
recording_rates        -- the sampling rate of each recording (opened, not read)

Metadata of user recordings
---------------------------
file_metadata      -- recordings and their metadata from a manifest, file names, a wear log
read_meta_manifest -- per file, a manifest CSV's tool, layer, round, wear_um, extra columns
meta_from_names    -- per file, the fields of a pattern like {tool}_L{layer}_R{round}.tdms
read_wear_log      -- per file, the wear of a log joined by file or by time
WearTimeline       -- VB between measurements at a snapshot's time in a recording
"""

from toolwatch.extract._batch import extract_features, make_executor, make_extractor
from toolwatch.extract._config import (
    STANDARD_MODEL_RATES,
    ExtractConfig,
    config_from_cli,
    extractor_from_mapping,
    load_config,
    model_rate_for,
    recording_rates,
)
from toolwatch.extract._meta import (
    WearTimeline,
    file_metadata,
    meta_from_names,
    read_meta_manifest,
    read_wear_log,
)
from toolwatch.extract._summary import ExtractionSummary, warning_summary
from toolwatch.extract._worker import channel_properties

__all__ = ["ExtractionSummary", "channel_properties", "extract_features", "make_executor",
           "make_extractor", "warning_summary"]
__all__ += ["STANDARD_MODEL_RATES", "ExtractConfig", "config_from_cli", "extractor_from_mapping",
            "load_config", "model_rate_for", "recording_rates"]
__all__ += ["WearTimeline", "file_metadata", "meta_from_names", "read_meta_manifest",
            "read_wear_log"]
