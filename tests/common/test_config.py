"""Config models: every error names its field and the accepted range."""

import pytest
from pydantic import ValidationError

from common.config import (
    PRESETS,
    Adaptation,
    Bilateral,
    Gains,
    HeartBand,
    Impedance,
    Scaling,
    describe_validation_error,
    preset,
)
from common.errors import ConfigError


@pytest.mark.parametrize(
    "model,kwargs,field,accepted",
    [
        (Impedance, dict(m=-1.0, c=1.0, k=1.0), "m", "gt 0"),
        (Impedance, dict(m=1.0, c=0.0, k=1.0), "c", "gt 0"),
        (Impedance, dict(m=1.0, c=1.0, k=float("nan")), "k", "finite"),
        (Scaling, dict(k_p=0.0), "k_p", "gt 0"),
        (Scaling, dict(k_f=1000.0), "k_f", "le 100"),
        (HeartBand, dict(hr_min_bpm=5.0), "hr_min_bpm", "gt 10"),
        (Gains, dict(eta1=-3.0), "eta1", "gt 0"),
        (Gains, dict(tanh_slope=float("inf")), "tanh_slope", "finite"),
        (Adaptation, dict(gamma=0.0), "gamma", "gt 0"),
        (Adaptation, dict(law="magic"), "law", "'pure' or 'robust'"),
    ],
)
def test_errors_name_field_and_range(model, kwargs, field, accepted):
    with pytest.raises(ValidationError) as ei:
        model(**kwargs)
    line = describe_validation_error(ei.value)
    assert line.startswith(field)
    assert accepted in line
    assert "\n" not in line


def test_unknown_fields_are_rejected():
    with pytest.raises(ValidationError) as ei:
        Impedance(m=1.0, c=1.0, k=1.0, stiffnes=3.0)
    assert "stiffnes" in describe_validation_error(ei.value)


def test_models_are_frozen():
    imp = Impedance(m=1.0, c=1.0, k=1.0)
    with pytest.raises(ValidationError):
        imp.m = (2.0,)


def test_heart_band_order():
    with pytest.raises(ValidationError) as ei:
        HeartBand(hr_min_bpm=120, hr_max_bpm=60)
    assert "hr_min_bpm" in describe_validation_error(ei.value)


def test_per_axis_lengths_must_agree():
    with pytest.raises(ValidationError):
        Impedance(m=(1.0, 2.0), c=(1.0, 2.0, 3.0), k=1.0)
    imp = Impedance(m=(1.0, 2.0), c=3.0, k=(4.0, 5.0))
    m, c, k = imp.arrays(2)
    assert list(c) == [3.0, 3.0]


def test_presets_hold_the_papers_values():
    t1 = preset("table1")
    assert (t1.master.impedance.k, t1.master.impedance.c, t1.master.impedance.m) == (
        (4.0,),
        (11.2,),
        (16.0,),
    )
    assert (t1.slave.impedance.k, t1.slave.impedance.c, t1.slave.impedance.m) == (
        (100.0,),
        (2.8,),
        (0.04,),
    )
    assert (t1.scaling.k_f, t1.scaling.k_p) == (2.0, 0.7)
    t2 = preset("table2")
    assert (
        t2.master.impedance.m,
        t2.master.impedance.c,
        t2.slave.impedance.m,
        t2.slave.impedance.c,
    ) == ((4.0,), (5.6,), (0.011,), (0.467,))
    s = preset("slave-sluggish").slave.impedance
    assert (s.m, s.c, s.k) == ((25.0,), (70.0,), (100.0,))
    m = preset("master-soft").master.impedance
    assert (m.m, m.c, m.k) == ((4.0,), (2.8,), (1.0,))
    assert set(PRESETS) == {"table1", "table2", "slave-sluggish", "master-soft"}
    assert all(isinstance(p, Bilateral) for p in PRESETS.values())


def test_unknown_preset_lists_choices():
    with pytest.raises(ConfigError) as ei:
        preset("tabel1")
    assert "table1" in str(ei.value) and "master-soft" in str(ei.value)
