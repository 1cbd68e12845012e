"""Segment -> feature vector.

Extractors
----------
FeatureExtractor      -- the interface (names, extract(u, y, fs), to_config)
SignalStatsExtractor  -- the paper's 8 signal statistics of one vibration signal
NofrfExtractor        -- the paper's NOFRF features: preprocess -> identify -> GALEs -> |G_n|
from_config           -- build any extractor from its to_config() dict (by "kind")
select_structure      -- one NARX term set per tool life, from its training segments
channel_scale         -- the factors a channel scaling divides the input and output by
band_level            -- RMS of a signal over a band (the operating-point level)
signal_statistics     -- those statistics of one array

Feature tables
--------------
write_features        -- Parquet table: one row per segment, metadata then feature columns
read_features         -- (meta, X, names), optionally the extractor config
read_features_config  -- the table's stored names, extractor config and version
META_COLUMNS          -- the metadata columns of every table
check_query           -- refuse a row condition on an empty or unknown column, naming it
"""

from toolwatch.features._base import FeatureExtractor, from_config
from toolwatch.features._nofrf import INFO_COLUMNS, NofrfExtractor
from toolwatch.features._query import check_query, check_query_columns
from toolwatch.features._stats import STAT_NAMES, SignalStatsExtractor, signal_statistics
from toolwatch.features._structure import select_structure
from toolwatch.features._table import (
    META_COLUMNS,
    read_features,
    read_features_config,
    write_features,
)
from toolwatch.features._units import band_level, channel_scale

__all__ = ["STAT_NAMES", "FeatureExtractor", "SignalStatsExtractor", "signal_statistics"]
__all__ += ["INFO_COLUMNS", "NofrfExtractor", "band_level", "channel_scale", "from_config",
            "select_structure"]
__all__ += ["check_query", "check_query_columns"]
__all__ += ["META_COLUMNS", "read_features", "read_features_config", "write_features"]
