"""benchmark/store/identity.py: whether a run's recorded commit trained on other code than HEAD's
(`scenebench status` marks such runs), on a real git repository made by the test."""
from __future__ import annotations

import subprocess

from benchmark.store.identity import code_changed_since, git_state


def _git(repo, *args) -> str:
    return subprocess.run(["git", "-c", "user.name=t", "-c", "user.email=t@t", *args], cwd=repo, check=True,
                          capture_output=True, text=True).stdout.strip()


def test_a_commit_is_older_code_only_when_models_or_datamodules_differ_from_head(tmp_path):
    repo = tmp_path / "repo"
    (repo / "models").mkdir(parents=True)
    (repo / "docs").mkdir()
    (repo / "models" / "net.py").write_text("WIDTH = 64\n")
    _git(repo, "init", "-q")
    _git(repo, "add", "-A")
    _git(repo, "commit", "-qm", "first")
    first = _git(repo, "rev-parse", "HEAD")
    (repo / "docs" / "notes.md").write_text("a note\n")
    _git(repo, "add", "-A")
    _git(repo, "commit", "-qm", "docs only")
    assert code_changed_since(first, repo) is False, "a change outside models/ and datamodules/"
    (repo / "models" / "net.py").write_text("WIDTH = 128\n")
    _git(repo, "commit", "-qam", "the model")
    assert code_changed_since(first, repo) is True
    assert code_changed_since(_git(repo, "rev-parse", "HEAD"), repo) is False
    assert code_changed_since("0" * 40, repo) is None, "a commit this clone does not have"
    assert code_changed_since("unknown", repo) is None


def test_a_run_is_dirty_for_changed_code_not_for_the_results_the_suite_writes(tmp_path):
    repo = tmp_path / "repo"
    (repo / "models").mkdir(parents=True)
    (repo / "results" / "quick").mkdir(parents=True)
    (repo / "models" / "net.py").write_text("WIDTH = 64\n")
    (repo / "results" / "quick" / "costs.csv").write_text("row,seconds\n")
    _git(repo, "init", "-q")
    _git(repo, "add", ".")
    _git(repo, "commit", "-qm", "first")
    head = _git(repo, "rev-parse", "HEAD")
    assert git_state(repo) == (head, False)
    (repo / "results" / "quick" / "costs.csv").write_text("row,seconds\npointnet_xyz,12.0\n")
    (repo / "notes.txt").write_text("untracked\n")
    assert git_state(repo) == (head, False), "a runner's costs.csv and untracked files leave the code clean"
    (repo / "models" / "net.py").write_text("WIDTH = 128\n")
    assert git_state(repo) == (head, True)
