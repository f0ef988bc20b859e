"""The MLflow UI of `make ui` in a real browser (Debian's Chromium through its chromedriver):
the runs table of a Table 1 experiment lists its runs with the held-out test and validation
accuracies in %, best first, and a
deep run's page shows its training and validation curves before the summary and per-class
charts. Screenshots go to test-artifacts/ui/ for a person to look at."""
from __future__ import annotations

import itertools
import os
import re
import shutil
import time
from pathlib import Path

import pytest

from tests.helpers.ui import REPO, serve_ui
from tests.reliability.conftest import runs_in_store, start_runner, write_experiment

pytestmark = pytest.mark.slow

ARTIFACTS = Path(os.environ.get("SCENEBENCH_TEST_ARTIFACTS", REPO / "test-artifacts")) / "ui"
ROWS = [
    {"row": "colour_hist", "method": "Colour histogram", "baseline": "colour_histogram"},
    {"row": "pointnet_xyz", "method": "PointNet", "configs": ["model/pointnet_xyz.yaml"],
     "overrides": ["--data.num_points", "128", "--trainer.max_epochs", "3", "--trainer.check_val_every_n_epoch", "1"]},
]


def _browser():
    from selenium import webdriver
    from selenium.webdriver.chrome.options import Options
    from selenium.webdriver.chrome.service import Service

    chromium, driver = shutil.which("chromium"), shutil.which("chromedriver")
    assert chromium and driver, "Debian's chromium and chromium-driver (make test installs them)"
    opts = Options()
    opts.binary_location = chromium
    for arg in ("--headless=new", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage",
                "--window-size=2200,1000"):
        opts.add_argument(arg)
    return webdriver.Chrome(service=Service(driver), options=opts)


def _wait_text(browser, present: list[str], timeout: float = 60.0) -> str:
    """The page's visible text once every string of ``present`` is on it."""
    deadline = time.monotonic() + timeout
    while True:
        text = browser.find_element("tag name", "body").text
        if all(p in text.splitlines() for p in present):
            return text
        assert time.monotonic() < deadline, f"missing {[p for p in present if p not in text.splitlines()]}:\n{text[:3000]}"
        time.sleep(0.5)


@pytest.fixture
def table1_store(smoke_cwd):
    from benchmark.store.config import profile_settings

    root = smoke_cwd / profile_settings("smoke")["data"]["data_root"]
    spaces = sorted({d.name[:9] for d in (root / "scans").iterdir() if d.is_dir()})[:4]  # four rooms, all their scans
    test = sorted(d.name for d in (root / "scans").iterdir() if d.name[:9] in spaces)
    (root / "test_scans.txt").write_text("".join(f"{t}\n" for t in test))  # held out: runs get a test accuracy
    exp = write_experiment(smoke_cwd / "table1.yaml", "table1", ROWS)
    db = smoke_cwd / "mlflow.db"
    runner = start_runner(exp, smoke_cwd, f"sqlite:///{db}")
    out, err = runner.communicate(timeout=400)
    assert runner.returncode == 0, out[-2000:] + err[-3000:]
    runs = runs_in_store(db)
    assert sorted(r["row"] for r in runs) == ["colour_hist", "pointnet_xyz"] and all(
        r["status"] == "FINISHED" for r in runs), runs
    return db


def test_make_ui_shows_the_runs_with_accuracy_and_a_run_with_its_curves(smoke_cwd, table1_store):
    from mlflow.tracking import MlflowClient

    store = f"sqlite:///{table1_store}"
    client = MlflowClient(store)
    exp = client.get_experiment_by_name("table1")
    deep = client.search_runs([exp.experiment_id], "tags.row = 'pointnet_xyz'")[0]
    ARTIFACTS.mkdir(parents=True, exist_ok=True)
    with serve_ui(smoke_cwd, store) as (base, _, log):
        links = log.read_text()
        from benchmark.store.tracking import run_page, runs_page

        assert runs_page(base, exp.experiment_id) in links, links  # `make ui` says where to look
        browser = _browser()
        try:
            browser.get(runs_page(base, exp.experiment_id))
            text = _wait_text(browser, ["colour_hist", "pointnet_xyz", "acc_pct/test", "acc_pct/val", "best_epoch",
                                        "params_m"])
            browser.save_screenshot(str(ARTIFACTS / "table1_runs.png"))
            assert "Model training" in text and "Traces" in text  # the model-training side of the UI
            lines = text.splitlines()
            assert lines.index("acc_pct/test") + 1 == lines.index("acc_pct/val"), "test beside validation"
            m = deep.data.metrics  # in % as the tables show them, not a fraction with nine digits
            for key in ("acc_pct/test", "acc_pct/val"):
                assert m[key] == round(100 * m[{"acc_pct/test": "test/acc", "acc_pct/val": "val_best/acc"}[key]], 2)
                assert f"{m[key]:g}" in lines, (key, m[key], text[:3000])
            # best first: the table is sorted by the held-out test accuracy, descending
            acc = {r: client.search_runs([exp.experiment_id], f"tags.row = '{r}'")[0].data.metrics["acc_pct/test"]
                   for r in ("colour_hist", "pointnet_xyz")}
            seen = list(dict.fromkeys(ln for ln in lines if ln in acc))  # name column first
            if len(set(acc.values())) == 2:  # a tie on the few test scans has no order to check
                assert seen == sorted(acc, key=lambda r: -acc[r]), text[:2000]

            browser.get(run_page(base, exp.experiment_id, deep.info.run_id))
            text = _wait_text(browser, ["pointnet_xyz", "train", "val", "val_best"])
            # sections come in the order of their names: acc_pct (Table 1's numbers) and test before train
            train = browser.find_element("xpath", "//*[normalize-space(text())='train']")
            browser.execute_script("arguments[0].scrollIntoView({block: 'start'});", train)
            _wait_text(browser, ["pointnet_xyz (train/loss)"])  # the charts draw once they are in view
            browser.save_screenshot(str(ARTIFACTS / "pointnet_xyz_run.png"))
            lines = text.splitlines()  # a section's header is followed by its chart count, "(7)"
            sections = [ln for ln, nxt in itertools.pairwise(lines) if re.fullmatch(r"\(\d+\)", nxt)]
            assert sections.index("train") < sections.index("val") < sections.index("val_best"), \
                f"the curves come before the summaries and per-class charts: {sections}"
            assert len(browser.find_elements("css selector", "svg.main-svg")) >= 2, "the loss and accuracy charts"
        finally:
            browser.quit()
    assert (ARTIFACTS / "table1_runs.png").stat().st_size > 10_000
