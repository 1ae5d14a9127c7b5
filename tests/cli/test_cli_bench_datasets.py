"""``loc2d bench`` finds the real datasets from the current folder, or takes ``--datasets DIR``."""

from __future__ import annotations

from loc2d.bench import find_datasets
from loc2d.cli import main


def test_find_datasets_from_the_current_folder(tmp_path, monkeypatch):
    (tmp_path / "shared" / "datasets" / "intel_lab").mkdir(parents=True)
    project = tmp_path / "project"
    project.mkdir()
    monkeypatch.delenv("LOC2D_DATASETS", raising=False)
    monkeypatch.chdir(project)
    assert find_datasets() == tmp_path / "shared" / "datasets"
    monkeypatch.setenv("LOC2D_DATASETS", str(tmp_path / "shared" / "datasets"))
    assert find_datasets() == tmp_path / "shared" / "datasets"
    assert find_datasets(tmp_path / "x") == tmp_path / "x"


def test_bench_names_the_datasets_it_uses_and_rejects_a_missing_folder(tmp_path, capsys):
    rc = main(["bench", "--only", "nonexistent-group", "--datasets", str(tmp_path)])
    assert rc == 1
    out = capsys.readouterr()
    assert f"[bench] datasets: {tmp_path}" in out.out
    assert "--only" in out.err
    rc = main(["bench", "--only", "features", "--datasets", str(tmp_path / "missing")])
    assert rc == 1
    assert "--datasets" in capsys.readouterr().err
