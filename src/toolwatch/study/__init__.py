"""The paper's experiment: train and monitor over tools, Table II.

Running the study
-----------------
run_study          -- manifest of round cuts -> feature tables, charts per tool, Table II
run_demo           -- simulate the paper's experiment (cached) and run the study on it
summarize          -- sentences saying what the method did, computed from a result
StudyResult        -- everything a study computed (tables, charts, timings, versions)
ChartTrace         -- one chart over one tool's life, training then monitoring
Skipped            -- a tool (or chart) the study could not train, with the reason
check_tools        -- before extraction: the tools that cannot be trained, and why
load_study         -- read saved results back (``toolwatch report`` uses it)
save_study         -- write results to a folder
software_versions  -- Python and library versions, for the report

Manifest and Table II
---------------------
read_manifest      -- read and check the CSV listing file, tool, layer, round, wear_um
table_ii           -- Table II: wear-threshold round, alarm round and wear, paper's charts
alternatives_table -- the alternative charts' alarms, one row per tool and chart
when_text          -- a signed round-cut distance in words ("4 round cuts late")
paper_table_ii     -- the paper's Table II in the same layout
paper_tool         -- the paper's name of a tool ("1" -> "T1")
alarm_rows         -- one numeric row per tool and chart (alarm, wear, rounds after VB)
round_label        -- the paper's name of a round cut, ``"L5-R4"``

Replication over seeds (docs/study.md, pre-registered measures)
---------------------------------------------------------------
replicate              -- K seeds of wear lives + constant-wear null lives -> replication.json
summarize_replication  -- sentences saying what the replication found
replication_markdown   -- the measures as Markdown tables
plan_lives             -- the lives of a replication (wear, then null per seed)
plot_replication       -- VB at first alarm per feature set x chart, false alarms on null lives
count_alarms           -- alarms of a k-in-a-row rule, restarting after each
quantile_summary       -- n, median, 10 % and 90 % quantiles
wear_summary           -- measures on wear lives, per feature set x chart
null_summary           -- measures on null lives: false alarms, run lengths, ARL0 verdicts
arl_verdict            -- reported ARL0 within 2x of the observed one, in words
round_scatter          -- within-round SD of log10 mean |G_n|
harmonic_amplitudes    -- Hann-windowed DFT amplitude at given frequencies
HarmonicAmplitudeExtractor -- baseline: base-signal amplitudes at k x TPF
ChannelRmsExtractor    -- baseline: RMS of each channel
wear_variant           -- check the demo's constant-wear / freeze options

Constants
---------
PAPER_CHART        -- the paper's chart parameters (PCA 99 %, w = 20, KDE 0.1 %, 7 in a row)
DEFAULT_CHARTS     -- the charts run per tool (paper's, no-window, MEWMA, bootstrap, scaled)
PAPER_TABLE_II     -- the paper's published alarm rounds and wear values
NULL_WEAR_UM       -- VB of the null lives (100 and 150 µm), fixed before any replication
REPLICATE_SCALES   -- full and quick replication scales
"""

from toolwatch.study._baselines import (
    ChannelRmsExtractor,
    HarmonicAmplitudeExtractor,
    harmonic_amplitudes,
)
from toolwatch.study._demo import DEMO_SCALES, disk_usage, run_demo, summarize, wear_variant
from toolwatch.study._extract import META_COLUMNS, extract_features
from toolwatch.study._figure import plot_replication
from toolwatch.study._manifest import read_manifest, round_label
from toolwatch.study._measures import (
    arl_verdict,
    count_alarms,
    null_summary,
    quantile_summary,
    round_scatter,
    wear_summary,
)
from toolwatch.study._plan import check_tools
from toolwatch.study._replicate import (
    NULL_WEAR_UM,
    REPLICATE_SCALES,
    plan_lives,
    replicate,
    replication_markdown,
    summarize_replication,
)
from toolwatch.study._run import (
    DEFAULT_CHARTS,
    PAPER_CHART,
    StudyResult,
    default_extractors,
    load_study,
    run_study,
    save_study,
    software_versions,
)
from toolwatch.study._table import (
    NO_ALARM,
    NOT_MEASURED,
    PAPER_TABLE_II,
    alarm_rows,
    alternatives_table,
    paper_table_ii,
    paper_tool,
    table_ii,
    when_text,
)
from toolwatch.study._types import ChartTrace, Skipped

__all__ = [
    "NULL_WEAR_UM", "REPLICATE_SCALES", "ChannelRmsExtractor", "HarmonicAmplitudeExtractor",
    "arl_verdict", "count_alarms", "harmonic_amplitudes", "null_summary", "plan_lives",
    "plot_replication", "quantile_summary", "replicate", "replication_markdown", "round_scatter",
    "summarize_replication", "wear_summary", "wear_variant",
    "DEFAULT_CHARTS", "DEMO_SCALES", "META_COLUMNS", "NOT_MEASURED", "NO_ALARM", "PAPER_CHART",
    "PAPER_TABLE_II", "ChartTrace", "StudyResult", "alarm_rows", "default_extractors",
    "disk_usage", "extract_features", "load_study", "paper_table_ii", "paper_tool", "read_manifest",
    "round_label", "run_demo", "run_study", "save_study", "software_versions", "summarize",
    "table_ii", "Skipped", "alternatives_table", "check_tools", "when_text",
]
