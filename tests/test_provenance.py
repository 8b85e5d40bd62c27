"""The git revision recorded beside every result."""
import shutil
import subprocess

import pytest

from truckride.provenance import git_revision

pytestmark = pytest.mark.skipif(shutil.which("git") is None, reason="needs git")


def _git(repo, *args):
    subprocess.run(["git", *args], cwd=repo, check=True, capture_output=True)


def test_dirty_means_code_changes_not_rewritten_results(tmp_path):
    """A regeneration rewrites committed results before it records its provenance: a change
    under results/ leaves the revision clean, a change anywhere else marks it dirty, and the
    check reads the same from a subfolder as from the top."""
    repo = tmp_path / "repo"
    (repo / "src").mkdir(parents=True)
    (repo / "results" / "study").mkdir(parents=True)
    (repo / "src" / "model.py").write_text("K = 1\n")
    (repo / "results" / "study" / "table.csv").write_text("a\n1\n")
    _git(repo, "init", "-q")
    _git(repo, "add", ".")
    _git(repo, "-c", "user.name=t", "-c", "user.email=t@t", "commit", "-qm", "start")
    head = subprocess.run(["git", "rev-parse", "HEAD"], cwd=repo, capture_output=True, text=True).stdout.strip()
    assert git_revision(repo) == {"commit": head, "dirty": False}
    (repo / "results" / "study" / "table.csv").write_text("a\n2\n")
    assert git_revision(repo / "src") == {"commit": head, "dirty": False}
    (repo / "src" / "model.py").write_text("K = 2\n")
    assert git_revision(repo / "results") == {"commit": head, "dirty": True}


def test_outside_a_checkout_the_revision_is_unknown(tmp_path):
    assert git_revision(tmp_path) == {"commit": None, "dirty": None}
