"""benchmark/run/fit_process.py: which fits fork, and a forked child's exit status and one-line error."""
import pytest

from benchmark.run import fit_process
from benchmark.run.fit_process import FitProcess, forkable


@pytest.mark.parametrize("argv, fork", [
    (["fit", "--profile", "smoke"], True),
    (["fit", "--trainer.devices", "1"], True),
    (["fit", "--trainer.devices=1"], True),
    (["fit", "--trainer.devices", "2"], False),
    (["fit", "--trainer.devices=auto"], False),
    (["fit", "--trainer.strategy", "ddp"], False),
    (["fit", "--trainer.num_nodes", "2"], False),
])
def test_only_one_process_fits_fork(argv, fork):
    assert forkable(argv) is fork


def test_a_source_file_changed_since_the_server_started_means_a_new_process(monkeypatch):
    monkeypatch.setattr(fit_process, "_stamp", fit_process._source_stamp())
    assert forkable(["fit"])
    changed = (("benchmark/models.py", 0, 0),) + fit_process._stamp
    monkeypatch.setattr(fit_process, "_stamp", changed)
    assert not forkable(["fit"]), "the server's code is not the code on disk"


def test_a_forked_child_gives_the_clis_exit_status_and_one_line_error(tmp_path):
    out = tmp_path / "stdout.txt"
    proc = FitProcess(["classify", str(tmp_path / "none.ply"), "--checkpoint", str(tmp_path / "none.ckpt")],
                      env={"MLFLOW_TRACKING_URI": f"sqlite:///{tmp_path / 'm.db'}"}, cwd=tmp_path, stdout=out)
    err = "".join(proc.stderr)
    assert proc.wait() == 2
    assert err.startswith("scenebench: error:") and len(err.strip().splitlines()) == 1, err
    assert "none.ckpt" in err or "none.ply" in err, err
