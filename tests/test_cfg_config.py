"""The one extractor configuration: defaults that adapt to the recording, the same object
from TOML, flags and Python, unknown keys named with the nearest valid one."""

import json

import numpy as np
import pytest

from toolwatch._errors import DataError, FileFormatError
from toolwatch.cli._common import NONFINITE_KEY, json_text
from toolwatch.extract import (
    ExtractConfig,
    config_from_cli,
    extractor_from_mapping,
    load_config,
    model_rate_for,
)
from toolwatch.features import NofrfExtractor, SignalStatsExtractor


def test_default_model_rate_is_the_largest_standard_rate_at_or_below_fs():
    # the paper's 51.2 kHz / 20, and what a 10 kHz, 1 kHz and 250 Hz recording get
    assert model_rate_for(51200.0) == 2560.0
    assert model_rate_for(10000.0) == 2560.0
    assert model_rate_for(2500.0) == 2048.0
    assert model_rate_for(1000.0) == 1000.0
    assert model_rate_for(250.0) == 250.0
    with pytest.raises(DataError, match="below the lowest model rate 50 Hz"):
        model_rate_for(40.0)


def test_a_band_that_cannot_fit_is_refused_with_the_reason():
    # issue 14: "target_fs 2560 Hz is above the sampling rate 250 Hz" gave advice no
    # flag could follow; now the default adapts and the band is what is refused
    cfg = ExtractConfig()
    with pytest.raises(DataError, match=r"order-3 band of --band 167 177 reaches 531 Hz, "
                                        r"not below 0.4 x the model rate 250 Hz = 100 Hz"):
        cfg.extractor(250.0)
    with pytest.raises(DataError, match=r"--model-rate 2560 Hz is above the sampling rate "
                                        r"250 Hz"):
        ExtractConfig(model_rate=2560.0, band=(20.0, 22.0)).extractor(250.0)
    # a band that fits goes through at the recording's own rate
    ex = ExtractConfig(band=(20.0, 22.0)).extractor(250.0)
    assert ex.preprocess.target_fs == 250.0
    # 3 x 177 = 531 Hz is below 0.4 x 2000 = 800 Hz but not below 0.4 x 1000 = 400 Hz
    assert ExtractConfig().extractor(2000.0).preprocess.target_fs == 2000.0
    with pytest.raises(DataError, match="reaches 531 Hz"):
        ExtractConfig().extractor(1000.0)
    assert ExtractConfig(orders=2).resolved_model_rate(1000.0) == 1000.0  # 354 < 400
    # an excitation the model rate cannot hold is refused here too, not per segment
    with pytest.raises(DataError, match=r"2560 / 0.3 = 8533.33"):
        ExtractConfig(resolution=0.3).extractor(51200.0)


def test_toml_flags_and_python_give_the_same_extractor(tmp_path):
    path = tmp_path / "extract.toml"
    path.write_text('band = [60, 64]\norders = 2\nmodel_rate = 1000\nlags = [2, 3]\n'
                    'degree = 2\nterms = 6\nlog = true\nscaling = [0.1, 0.2]\n'
                    'amplitude = "paper"\nlength = 0.5\nevery = 0.5\n'
                    'input = "spindle"\noutput = "base"\n')
    from_file = load_config(path)
    from_flags = config_from_cli(None, band=(60.0, 64.0), orders=2, model_rate=1000.0,
                                 lags=(2, 3), degree=2, terms=6, log=True, scaling="0.1,0.2",
                                 amplitude="paper", length=0.5, every=0.5, input="spindle",
                                 output="base")
    in_python = ExtractConfig(band=(60, 64), orders=2, model_rate=1000, lags=(2, 3),
                              degree=2, terms=6, log=True, scaling=(0.1, 0.2),
                              amplitude="paper", length=0.5, every=0.5, input="spindle",
                              output="base")
    assert from_file == from_flags == in_python
    assert in_python.channels == ("spindle", "base")
    ex = in_python.extractor(1000.0)
    # built independently: the NofrfExtractor these settings name
    direct = NofrfExtractor(preprocess={"detrend": "linear", "target_fs": 1000.0},
                            identify={"ny": 2, "nu": 3, "degree": 2, "max_terms": 6},
                            band=(60.0, 64.0), orders=2, amplitude="paper", log=True,
                            scaling=(0.1, 0.2))
    assert ex.to_config() == direct.to_config()
    # flags override the file, a flag not given (None) keeps the file's value
    both = config_from_cli(path, orders=3, band=None)
    assert both.orders == 3 and both.band == (60.0, 64.0)
    # the defaults are the paper's extractor
    assert ExtractConfig().extractor(51200.0).to_config() == NofrfExtractor().to_config()


def test_a_wrong_key_names_itself_and_the_nearest_valid_one(tmp_path):
    path = tmp_path / "extract.toml"
    path.write_text("band = [60, 64]\nmodel_fs = 1000\n")
    with pytest.raises(DataError, match=r"extract.toml: unknown key 'model_fs'; did you "
                                        r"mean 'model_rate'\?"):
        load_config(path)
    path.write_text("orders = 'three'\n")
    with pytest.raises(DataError, match=r"extract.toml: orders \(--orders\) must be an "
                                        r"integer"):
        load_config(path)
    path.write_text("band = [60, 64\n")
    with pytest.raises(FileFormatError, match="is not a TOML file"):
        load_config(path)
    with pytest.raises(FileFormatError, match="no configuration file"):
        load_config(tmp_path / "none.toml")
    with pytest.raises(DataError, match=r"--band apply to the NOFRF features only"):
        ExtractConfig(features="stats", band=(1.0, 2.0))


def test_extractor_from_mapping_takes_both_schemas():
    # the ExtractConfig keys (what a TOML file or a service request holds) ...
    ex = extractor_from_mapping({"band": [60, 64], "orders": 2, "model_rate": 1000})
    assert isinstance(ex, NofrfExtractor) and ex.preprocess.target_fs == 1000.0
    assert isinstance(extractor_from_mapping({"features": "stats"}), SignalStatsExtractor)
    # ... and a stored extractor config (a feature table's or a monitor file's)
    stored = NofrfExtractor(orders=2).to_config()
    assert extractor_from_mapping(stored).to_config() == stored
    with pytest.raises(DataError, match=r"unknown key 'bands'; did you mean 'band'\?"):
        extractor_from_mapping({"bands": [60, 64]})
    with pytest.raises(DataError, match=r"unknown NOFRF extractor option 'orderz'; did you "
                                        r"mean 'orders'\?"):
        extractor_from_mapping({**stored, "orderz": 2})


def test_json_output_is_strict_with_the_nonfinite_values_named():
    # issue 14: `info --json` printed "rms": Infinity, which is not JSON
    text = json_text({"rms": np.float64(np.inf), "x": [1.0, np.nan], "n": np.int64(3)})
    doc = json.loads(text, parse_constant=lambda c: pytest.fail(f"non-JSON {c}"))
    assert doc == {"rms": None, "x": [1.0, None], "n": 3, NONFINITE_KEY: ["rms", "x[1]"]}
    assert NONFINITE_KEY not in json.loads(json_text({"a": 1.0}))
