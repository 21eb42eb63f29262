"""egr-train's command line at its edges: resume=<dir> makes no default directory beside the
run, a quoted hydra.run.dir is the directory Hydra reads, and a file-size limit is one line
naming the run (nothing left behind when nothing could be written)."""

from __future__ import annotations

import resource
import subprocess
import sys

import pytest

from egr_gp.training.cli import override_values, with_run_dir_of_resume

TINY = [
    "experiment=demo",
    "trainer.iterations=2",
    "trainer.batch_size=4",
    "trainer.threads=1",
    "trainer.progress=false",
    "trainer.figures=false",
]


def _train(cwd, *args, fsize: int | None = None):
    def limit():
        if fsize is not None:
            resource.setrlimit(resource.RLIMIT_FSIZE, (fsize, fsize))

    return subprocess.run(
        [sys.executable, "-m", "egr_gp.training.cli", *TINY, *args],
        cwd=cwd,
        capture_output=True,
        text=True,
        timeout=300,
        preexec_fn=limit,
    )


def test_override_values_read_as_hydra_reads_them():
    values = override_values(["hydra.run.dir='runs/x'", "resume=auto", "+a.b=1", "-m"])
    assert values == {"hydra.run.dir": "runs/x", "resume": "auto", "a.b": "1"}
    assert with_run_dir_of_resume(["resume=runs/x"]) == ["resume=runs/x", "hydra.run.dir=runs/x"]
    assert with_run_dir_of_resume(["resume=auto"]) == ["resume=auto"]
    given = ["resume=runs/x", "hydra.run.dir=runs/x"]
    assert with_run_dir_of_resume(given) == given


@pytest.mark.slow
def test_resume_of_a_directory_and_a_quoted_run_dir_make_no_stray_directories(tmp_path):
    first = _train(tmp_path, "hydra.run.dir='runs/x'")
    assert first.returncode == 0, first.stderr
    assert (tmp_path / "runs" / "x" / "metrics.csv").is_file()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["runs"]  # no "'runs" beside it
    more = _train(tmp_path, "resume=runs/x", "trainer.iterations=3")
    assert more.returncode == 0, more.stderr
    assert len((tmp_path / "runs" / "x" / "metrics.csv").read_text().splitlines()) == 4
    assert sorted(p.name for p in tmp_path.iterdir()) == ["runs"]  # no outputs/<date>/<time>


@pytest.mark.slow
@pytest.mark.parametrize("fsize", [0, 1024])
def test_a_file_size_limit_is_one_line_naming_the_run(tmp_path, fsize):
    out = _train(tmp_path, "hydra.run.dir=r", fsize=fsize)
    assert out.returncode == 2, out.stderr
    lines = [line for line in out.stderr.splitlines() if "error" in line]
    assert len(lines) == 1 and lines[0].startswith("egr-train: error:"), out.stderr
    assert "Traceback" not in out.stderr
    if fsize == 0:  # nothing could be written: nothing is left, the lock included
        assert "no usable temporary directory" in lines[0]
        assert not (tmp_path / "r").exists()
    else:
        assert lines[0].endswith(f"File too large while writing the run in {tmp_path / 'r'}")
