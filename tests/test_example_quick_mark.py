"""A ``--quick`` run of a figure script says that it is not a measurement: in its metrics JSON
(``quick_run``), on its figures (stamped) and on stderr, whichever script it is; a full run
carries no mark (issue 35: a quick output must not pass for the figure it stands for)."""

import importlib
import json
import sys

import matplotlib.pyplot as plt
from example_loader import EXAMPLES, load_example


def _common():
    if str(EXAMPLES) not in sys.path:
        sys.path.insert(0, str(EXAMPLES))
    return importlib.import_module("_common")


def test_a_quick_script_run_marks_its_metrics_and_says_so(tmp_path, capsys):
    common = _common()
    metrics = load_example("cpg_analysis.py").main(["--quick", "--out", str(tmp_path)])
    written = json.loads(next(tmp_path.rglob("*.json")).read_text())
    assert written["quick_run"] == common.QUICK_NOTE
    assert common.QUICK_NOTE in capsys.readouterr().err
    assert metrics is not None


def test_the_mark_follows_each_parse(tmp_path):
    common = _common()
    parser = common.make_parser("demo", "demo")
    for argv, marked in ((["--quick"], True), ([], False)):
        parser.parse_args(argv)
        common.write_metrics(tmp_path / "m.json", {"x": 1.0})
        assert ("quick_run" in json.loads((tmp_path / "m.json").read_text())) is marked
        fig = plt.figure()
        common.save_figure(fig, tmp_path / "f.png")
        stamped = any("not a measurement" in text.get_text() for text in fig.texts)
        assert stamped is marked
