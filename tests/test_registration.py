"""A study's registration: the hash of what its file registers, the study and hash its runs record, and the
report's count of the runs trained under it."""

from types import SimpleNamespace

import pytest

from trifinger_mj.paths import data_dir
from trifinger_mj.provenance import STUDY_ENV, launched_under, study_env
from trifinger_mj.study.definition import load_study, registration_of
from trifinger_mj.study.report import registration_groups
from trifinger_mj.yaml_files import load_yaml

pytestmark = pytest.mark.unit

TINY = data_dir("conf") / "study" / "tiny.yaml"


def test_the_registration_changes_with_what_is_registered_not_with_how_runs_are_launched():
    raw = load_yaml(TINY)
    base = registration_of(raw)
    assert len(base) == 16 and base == registration_of(dict(reversed(list(raw.items()))))  # order is no content
    assert registration_of({**raw, "jobs": 1, "launch": "runs", "description": "x", "rate": {"steps_per_s": 1}}) == base
    assert registration_of({**raw, "seeds": [0, 1, 2]}) != base
    assert registration_of({**raw, "report": {**raw.get("report", {}), "relative_margin": 0.1}}) != base
    assert load_study(TINY).registration == base


def test_a_run_reads_the_registration_it_was_launched_under(monkeypatch):
    monkeypatch.delenv(STUDY_ENV, raising=False)
    assert launched_under() is None
    monkeypatch.setenv(*study_env("small@v2", "0123abcd").popitem())
    assert launched_under() == {"study": "small@v2", "registration": "0123abcd"}  # the hash follows the last @
    for malformed in ("", "small", "small@", "@0123"):
        monkeypatch.setenv(STUDY_ENV, malformed)
        assert launched_under() is None


def test_the_report_groups_runs_by_their_registration():
    study = SimpleNamespace(name="final", registration="aaaa")
    runs = [SimpleNamespace(condition="scratch", seed=s, summary=summary) for s, summary in enumerate([
        {"launched_under": {"study": "final", "registration": "aaaa"}},
        {"launched_under": {"study": "final", "registration": "bbbb"}},  # the file changed since
        {"launched_under": {"study": "small", "registration": "aaaa"}},  # another study's copy
        {},  # trained by hand
    ])]
    groups = registration_groups(study, runs)
    assert groups == {"this": ["scratch/seed=0"], "other": ["scratch/seed=1 (final@bbbb)", "scratch/seed=2 (small@aaaa)"],
                      "unrecorded": ["scratch/seed=3"]}
