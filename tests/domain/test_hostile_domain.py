"""Hostile inputs to the domain API: empty batches, no POIs, absurd couplings, half precision,
and layout files holding infinities. Each returns shapes, zeros or a ValueError naming the
culprit, never another exception."""

from __future__ import annotations

import re

import pytest
import torch
import yaml

from egr_gp.domain import rewards as R
from egr_gp.domain.layout_files import MAX_LAYOUT_BYTES
from egr_gp.domain.layouts import MAX_POIS, FileLayoutConfig, draw_layout

GEN = torch.Generator().manual_seed(0)


@pytest.mark.parametrize("b, p", [(0, 3), (4, 0), (0, 0)])
def test_empty_batches_and_no_pois_give_shaped_empty_or_zero_results(b, p):
    pos = torch.rand(b, 5, 2, generator=GEN) * 10
    pois = torch.rand(b, p, 2, generator=GEN) * 10
    traj = torch.rand(b, 4, 5, 2, generator=GEN) * 10
    assert R.step_dpp_rewards(pos, pois, 1.0, 3.0, 2, 3).shape == (b, 5, 3)
    assert R.dpp_rewards(traj, pois, 1.0, 3.0, 2, 3).shape == (b, 5, 3)
    assert R.step_difference_rewards(pos, pois, 1.0, 3.0, 2).shape == (b, 5)
    cf = R.counterfactual_poi_scores(pos, pois, 1.0, 3.0, 2, max_partners=3)
    assert cf.base.shape == (b, p) and cf.removed.shape == (b, 5, p)
    assert cf.added.shape == (b, 5, 3, p)
    if b:  # no POI, no reward: zeros, not an error
        assert (R.step_dpp_rewards(pos, pois, 1.0, 3.0, 2, 3) == 0).all()
        assert (R.system_reward(pos, pois, 1.0, 3.0, 2) == 0).all()


@pytest.mark.parametrize("coupling", [10**19, 1e19, 2**63 - 1, torch.tensor([1e30])])
def test_a_huge_coupling_scores_zero_without_overflow(coupling):
    pois = torch.tensor([[[5.0, 5.0]]])
    pos = torch.full((1, 6, 2), 5.0)  # every rover on the POI
    assert R.system_reward(pos, pois, 1.0, 3.0, coupling).item() == 0.0
    assert (R.step_difference_rewards(pos, pois, 1.0, 3.0, coupling) == 0).all()
    assert (R.step_dpp_rewards(pos, pois, 1.0, 3.0, coupling, 4) == 0).all()
    assert (R.dpp_rewards(torch.stack([pos, pos], 1), pois, 1.0, 3.0, coupling, 4) == 0).all()


def test_half_precision_inputs_are_computed_in_float32():
    # values this large overflow float16 (max 65504): D and D++ became inf - inf = NaN
    pos = torch.tensor([[[5.0, 5.0], [5.5, 5.0], [20.0, 20.0]]])
    pois = torch.tensor([[[5.0, 5.2]]])
    values = torch.tensor([[60000.0]])
    ref_d = R.step_difference_rewards(pos.double(), pois.double(), values.double(), 3.0, 2)
    ref_dpp = R.step_dpp_rewards(pos.double(), pois.double(), values.double(), 3.0, 2, 2)
    d = R.step_difference_rewards(pos.half(), pois.half(), values.half(), 3.0, 2)
    dpp = R.step_dpp_rewards(pos.half(), pois.half(), values.half(), 3.0, 2, 2)
    assert d.dtype == dpp.dtype == torch.float32
    assert torch.isfinite(d).all() and torch.isfinite(dpp).all()
    torch.testing.assert_close(d.double(), ref_d, rtol=2e-3, atol=0.0)
    torch.testing.assert_close(dpp.double(), ref_dpp, rtol=2e-3, atol=0.0)


@pytest.mark.parametrize(
    "row, field",
    [
        ("{x: 5, y: 5, radius: .inf}", "pois[0].radius"),
        ("{x: 5, y: 5, value: .nan}", "pois[0].value"),
        ("{x: .inf, y: 5}", "pois[0].x"),
        ("{x: abc, y: 5}", "pois[0].x"),
        ("{x: 5, y: 5, coupling: 2.5}", "pois[0].coupling"),
    ],
)
def test_layout_files_with_non_finite_or_bad_fields_name_the_file_and_field(tmp_path, row, field):
    path = tmp_path / "world.yaml"
    path.write_text(f"pois:\n  - {row}\n")
    with pytest.raises(ValueError, match=re.escape(f"layout file {path}: {field}")):
        draw_layout(
            FileLayoutConfig(path=str(path)),
            batch_size=1,
            n_rovers=3,
            world=(30.0, 30.0),
            generator=torch.Generator().manual_seed(0),
        )


def test_layout_file_rover_starts_are_checked(tmp_path):
    path = tmp_path / "world.yaml"
    path.write_text("pois: [{x: 5, y: 5}]\nrovers: [[1, 1], [2, .inf]]\n")
    with pytest.raises(ValueError, match=r"rovers\[1\].y must be a finite number"):
        draw_layout(
            FileLayoutConfig(path=str(path)),
            batch_size=1,
            n_rovers=2,
            world=(30.0, 30.0),
            generator=torch.Generator().manual_seed(0),
        )


def _draw_file(path):
    return draw_layout(
        FileLayoutConfig(path=str(path)),
        batch_size=1,
        n_rovers=3,
        world=(30.0, 30.0),
        generator=torch.Generator().manual_seed(0),
    )


@pytest.mark.parametrize(
    "name, text, key, line",
    [
        ("w.yaml", "pois:\n  - {x: 5, y: 5, value: 1, value: 9}\n", "value", 2),
        ("w.yaml", "pois:\n  - {x: 5, y: 5}\npois:\n  - {x: 9, y: 9}\n", "pois", 3),
        ("w.yaml", "world: [30, 30]\npois: [{x: 5, y: 5}]\nworld: [10, 10]\n", "world", 3),
        ("w.json", '{"pois": [{"x": 5, "y": 5, "x": 20}]}', "x", None),
        ("w.json", '{"pois": [{"x": 5, "y": 5}], "pois": [{"x": 9, "y": 9}]}', "pois", None),
    ],
)
def test_layout_files_with_a_key_twice_are_refused_naming_the_key_and_file(
    tmp_path, name, text, key, line
):
    """safe_load and json.loads kept the last one silently."""
    path = tmp_path / name
    path.write_text(text)
    where = f" (line {line})" if line else ""
    with pytest.raises(
        ValueError, match=re.escape(f"{path} gives the key {key!r} twice in one mapping{where}")
    ):
        _draw_file(path)


def test_yaml_merge_keys_are_not_duplicates(tmp_path):
    path = tmp_path / "w.yaml"  # the anchor on a POI: a top-level key of its own is unknown
    path.write_text("pois:\n  - &b {y: 5, value: 2, x: 4}\n  - {<<: *b, x: 6}\n")
    lay = _draw_file(path)
    assert lay.values[0].tolist() == [2.0, 2.0] and lay.pois[0, :, 0].tolist() == [4.0, 6.0]


@pytest.mark.parametrize(
    "text, where, key",
    [
        ("pois:\n  - {x: 5, y: 5, radus: 12}\n", "pois[0]", "radus"),
        ("pois:\n  - {x: 5, y: 5}\n  - {x: 6, y: 6, Value: 2}\n", "pois[1]", "Value"),
        ("pois:\n  - {x: 5, y: 5}\ncoupling: 1\n", None, "coupling"),
        ("base: &b {y: 5}\npois:\n  - {<<: *b, x: 4}\n", None, "base"),
    ],
)
def test_layout_files_with_an_unknown_key_are_refused_naming_it_and_the_allowed_keys(
    tmp_path, text, where, key
):
    """`radus: 12` took the default radius, a top-level `coupling: 1` was ignored."""
    path = tmp_path / "w.yaml"
    path.write_text(text)
    at = f"layout file {path}" + (f": pois{where[4:]}" if where else "")
    allowed = "x, y, value, radius, coupling" if where else "pois, rovers, world"
    with pytest.raises(
        ValueError,
        match=re.escape(f"{at}: unknown key {key!r}; the allowed keys are {allowed}") + "$",
    ):
        _draw_file(path)


def test_a_layout_file_larger_than_its_bound_is_refused_before_parsing(tmp_path, monkeypatch):
    """200,000 POIs were refused by their count after a minute of parsing."""
    path = tmp_path / "w.yaml"
    row = "  - {x: 1, y: 1}\n"
    path.write_text("pois:\n" + row * (MAX_LAYOUT_BYTES // len(row)))
    size = path.stat().st_size
    assert size > MAX_LAYOUT_BYTES >= 256 * MAX_POIS

    def parse(*args, **kwargs):
        raise AssertionError("parsed")

    monkeypatch.setattr(yaml, "load", parse)
    with pytest.raises(
        ValueError,
        match=re.escape(f"{path} holds {size} bytes; a layout file must be at most "),
    ):
        _draw_file(path)
    with path.open("r+") as f:  # at the bound: read and parsed
        f.truncate(MAX_LAYOUT_BYTES)
    with pytest.raises(AssertionError, match="parsed"):
        _draw_file(path)


@pytest.mark.parametrize(
    "row, field",
    [
        ("{x: 5, y: 5, value: 1.0e+39}", "pois[0].value"),
        ("{x: 5, y: 5, radius: 1.0e+39}", "pois[0].radius"),
    ],
)
def test_layout_file_values_beyond_float32_are_refused(tmp_path, row, field):
    """A POI value of 1e39 became inf in the environment's float32 tensors."""
    path = tmp_path / "w.yaml"
    path.write_text(f"pois:\n  - {row}\n")
    with pytest.raises(ValueError, match=re.escape(f"{field} must be within the float32 range")):
        _draw_file(path)
