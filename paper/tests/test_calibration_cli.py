"""``python -m paper.calibration``: bad seeds, unknown experiments and out-of-range
values stop it with one line naming the argument or field and exit status 2, never a traceback
(called in-process through ``main(argv)``: every case fails before any rollout)."""

from __future__ import annotations

import pytest

from paper import calibration

PROG = "python -m paper.calibration: error: "


@pytest.mark.parametrize(
    "argv, named",
    [
        (["--seeds", "5-1"], "first <= last"),  # was ZeroDivisionError (no seeds)
        (["--seeds", "99999999999999999999"], "[0, 2^63 - 3]"),
        (["--seeds", "99999999999999999999-99999999999999999999"], "--seeds"),  # torch overflow
        (["--seeds", "9223372036854775807-9223372036854775807"], "--seeds"),  # seed + 2 overflows
        (["--seeds", "0-0", "experiment=nope"], "experiment/nope"),  # MissingConfigException
        (["--seeds", "0-0", "reward.alpha=-1"], "reward.alpha must be >= 0"),
        (["--seeds", "0-0", "trainer.seed=abc"], "trainer.seed=abc"),  # a wrong type
        (["--seeds", "0-0", "model.n_inducing=100000"], "model.n_inducing=100000 needs about"),
    ],
)
def test_bad_seeds_and_configs_give_one_line_and_exit_2(capsys, argv, named):
    with pytest.raises(SystemExit) as e:
        calibration.main(argv)
    err = capsys.readouterr().err
    assert e.value.code == 2
    assert len(err.strip().splitlines()) == 1, err  # no usage block, no traceback
    assert err.startswith(PROG) and named in err


def test_an_unknown_experiment_lists_the_options(capsys):
    with pytest.raises(SystemExit):
        calibration.main(["--seeds", "0-0", "experiment=unifrom"])
    err = capsys.readouterr().err
    assert "(available: " in err and "uniform_tight" in err


@pytest.mark.parametrize(
    "spec, seeds",
    [("0-9", range(10)), ("7", range(7, 8)), ("3-3", range(3, 4)), ("0-0", range(1))],
)
def test_seed_ranges_parse_inclusive(spec, seeds):
    assert calibration.parse_seeds(spec) == seeds
