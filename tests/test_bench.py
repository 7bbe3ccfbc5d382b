"""tools/bench.py's report and compare: docs/benchmarks.md written from --json output, two checkouts compared.

Nothing here asserts a timing: the report is fed fixed --json output, and compare's figures are only
checked to be there, for both sides.
"""

from __future__ import annotations

import json
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from kinrig.io.paths import find_course_data

ROOT = Path(__file__).resolve().parent.parent
BENCH = ROOT / "tools" / "bench.py"

RETARGET = {
    "critter": {
        "frames_per_s": 7935.0,
        "ik_frames_per_s": 7488.8,
        "mink_frames_per_s": 200.6,
        "speedup_vs_mink": 39.6,
        "ik_speedup_vs_mink": 37.3,
    },
    "armadillo": {
        "frames_per_s": 23543.9,
        "ik_frames_per_s": 31440.3,
        "mink_frames_per_s": 2009.1,
        "speedup_vs_mink": 11.7,
        "ik_speedup_vs_mink": 15.6,
    },
}
SERVO = {
    "servos": 12,
    "cycles_per_s": 3259.9,
    "overhead_ms_per_cycle": 0.2872,
    "sdk_ms_per_cycle": 0.3652,
    "driver_vs_sdk": 0.787,
    "wire_ms_1M": 2.8,
    "wire_ms_4M": 0.7,
}
DATE_LINE = re.compile(
    r"^\*\d{4}-\d\d-\d\d \d\d:\d\d · kinrig .+ · .+, \d+ cores, load .+ · Python \S+ · mujoco \S+ · numpy \S+.* · "
    r"`tools/bench.py (\w+) --json`\*$",
    re.MULTILINE,
)


def bench(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, str(BENCH), *args], capture_output=True, text=True, check=False)


def saved(folder: Path, name: str, result: dict) -> str:
    path = folder / f"{name}.json"
    path.write_text(json.dumps(result))
    return f"{name}={path}"


def blocks(text: str) -> dict[str, str]:
    return dict(re.findall(r"<!-- bench:(\w+) -->\n(.*?)<!-- /bench:\1 -->", text, re.DOTALL))


def test_report_writes_one_table_and_one_date_line_per_benchmark(tmp_path: Path) -> None:
    out = tmp_path / "benchmarks.md"
    done = bench("report", "--load", saved(tmp_path, "retarget", RETARGET), "--load", saved(tmp_path, "servo", SERVO),
                 "--out", str(out))  # fmt: skip
    assert done.returncode == 0, done.stderr
    text = out.read_text()
    assert text.startswith("# Benchmarks\n") and "The ratios are the goal" in text
    found = blocks(text)
    assert list(found) == ["retarget", "servo"]  # the sections' order, whatever the order given
    assert "| critter | 7,935 | 7,489 | 201 | 39.6× | 37.3× |" in found["retarget"]
    assert "| armadillo | 23,544 | 31,440 | 2,009 | 11.7× | 15.6× |" in found["retarget"]
    assert "| 12 | 0.287 | 0.365 | 0.79× | 3,260 | 2.80 | 0.70 |" in found["servo"]
    for name, block in found.items():
        assert block.startswith("## ") and block.count("\n|---") == 1
        assert [m.group(1) for m in DATE_LINE.finditer(block)] == [name]


def test_report_rewrites_only_the_sections_given_and_keeps_the_prose(tmp_path: Path) -> None:
    out = tmp_path / "benchmarks.md"
    loads = ["--load", saved(tmp_path, "retarget", RETARGET), "--load", saved(tmp_path, "servo", SERVO)]
    assert bench("report", *loads, "--out", str(out)).returncode == 0
    edited = out.read_text().replace("# Benchmarks\n", "# Benchmarks\n\nA sentence written by hand.\n")
    out.write_text(edited)
    faster = dict(SERVO, overhead_ms_per_cycle=0.2, driver_vs_sdk=0.548)
    (tmp_path / "later").mkdir()
    done = bench("report", "--load", saved(tmp_path / "later", "servo", faster), "--out", str(out))
    assert done.returncode == 0, done.stderr
    text = out.read_text()
    assert "A sentence written by hand." in text
    assert blocks(text)["retarget"] == blocks(edited)["retarget"]
    assert "| 12 | 0.200 | 0.365 | 0.55× |" in blocks(text)["servo"]


def test_report_refuses_bad_input_and_leaves_the_file(tmp_path: Path) -> None:
    out = tmp_path / "benchmarks.md"
    out.write_text("as it was\n")
    broken = tmp_path / "broken.json"
    broken.write_text('{"critter": ')
    for args, named in (
        (["--load", f"servo={tmp_path / 'missing.json'}"], "missing.json"),
        (["--load", f"retarget={broken}"], "broken.json"),
        (["--load", f"nosuch={broken}"], "nosuch"),
        (["nosuch"], "nosuch"),
    ):
        done = bench("report", *args, "--out", str(out))
        assert done.returncode == 2
        assert len(done.stderr.strip().splitlines()) == 1 and named in done.stderr
        assert out.read_text() == "as it was\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["benchmarks.md", "broken.json"]  # no temporary left


def test_compare_refuses_what_is_not_a_checkout(tmp_path: Path) -> None:
    for base, message in ((str(tmp_path), "no kinrig/"), ("no-such-revision", "neither a folder nor a revision")):
        done = bench("compare", "retarget", "--base", base)
        assert done.returncode == 2 and message in done.stderr and len(done.stderr.strip().splitlines()) == 1


def test_compare_measures_only_the_checkout_given_never_a_mix_with_the_installed_kinrig(tmp_path: Path) -> None:
    """A checkout without the modules the benchmark imports fails; an installed kinrig must not fill them in."""
    (tmp_path / "kinrig").mkdir()
    (tmp_path / "kinrig" / "__init__.py").write_text('"""a kinrig without its subpackages"""\n')
    done = bench("compare", "retarget", "--base", str(tmp_path), "--rounds", "1", "--", "--repeat", "1", "--no-mink")
    assert done.returncode == 1
    assert f"kinrig.core is not in {tmp_path.resolve()}" in done.stderr and "--harness each" in done.stderr


@pytest.mark.skipif(shutil.which("git") is None or not (ROOT / ".git").exists(), reason="not a git checkout")
def test_compare_runs_a_section_on_an_exported_revision_and_on_this_checkout() -> None:
    course = find_course_data()
    if course is None or not (course.parent / "motion" / "cmu_12_01_walk.bvh").is_file():
        pytest.skip("the shared motion folder is not here")
    head = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "HEAD"], capture_output=True, text=True, check=True)
    args = ["compare", "retarget", "--base", "HEAD", "--rounds", "1", "--json", "--", "--repeat", "1", "--no-mink"]
    done = bench(*args)
    assert done.returncode == 0, done.stderr
    summary = json.loads(done.stdout)
    assert summary["base"]["kinrig"] == head.stdout.strip()[:7] + " (HEAD)"
    assert summary["head"]["kinrig"].startswith(head.stdout.strip()[:7])
    base_run, head_run = summary["base"]["runs"][0], summary["head"]["runs"][0]
    assert base_run["argv"] == head_run["argv"] == ["--repeat", "1", "--no-mink"]
    assert set(base_run["result"]) == set(head_run["result"]) >= {"critter"}
    for figure in ("critter.frames_per_s", "critter.ik_frames_per_s"):
        row = summary["figures"][figure]
        assert row["base"] > 0 and row["head"] > 0 and row["head_over_base"] > 0
        assert len(row["base_rounds"]) == len(row["head_rounds"]) == 1


def test_the_gltf_section_measures_each_shared_character_and_reports_it(tmp_path: Path) -> None:
    if not (ROOT.parent / "shared" / "data" / "characters" / "RiggedSimple").is_dir():
        pytest.skip("the shared glTF characters are not here")
    run = bench("gltf", "--json", "--repeat", "1", "--frames", "2", "--rounds", "1")
    assert run.returncode == 0, run.stderr
    result = json.loads(run.stdout)
    assert "RiggedSimple" in result
    assert all(set(r) == {"import_ms", "lbs_ms", "mujoco_skin_ms"} for r in result.values())
    doc = tmp_path / "benchmarks.md"
    doc.write_text("# Benchmarks\n")
    report = bench("report", "gltf", "--out", str(doc), "--load", saved(tmp_path, "gltf", result))
    assert report.returncode == 0, report.stderr
    assert "| RiggedSimple |" in blocks(doc.read_text())["gltf"]


def test_the_gmr_section_skips_without_a_checkout_and_prepares_gmrs_human_frames(tmp_path: Path) -> None:
    run = bench("gmr", "--json", "--gmr", str(tmp_path))  # a folder without GMR in it
    assert run.returncode == 0 and json.loads(run.stdout) == {}, run.stderr
    walk = ROOT.parent / "shared" / "data" / "motion" / "cmu_12_01_walk.bvh"
    if not walk.is_file():
        pytest.skip("the shared CMU walk is not here")
    import numpy as np

    sys.path.insert(0, str(ROOT / "tools"))
    try:
        from bench.gmr import HEIGHT_M, LAFAN_FROM_CMU, gmr_frames
    finally:
        sys.path.remove(str(ROOT / "tools"))
    from kinrig.io.bvh import read_bvh

    motion = read_bvh(walk)
    gmr_frames(motion, tmp_path / "frames.npz")
    frames = np.load(tmp_path / "frames.npz")
    names = list(frames["names"])
    assert set(LAFAN_FROM_CMU) | {"LeftFootMod", "RightFootMod"} == set(names)
    positions, quats = frames["positions"], frames["quats"]
    assert positions.shape == (motion.num_frames, len(names), 3) and quats.shape == (motion.num_frames, len(names), 4)
    assert np.allclose(np.linalg.norm(quats, axis=2), 1.0)
    hips, foot = positions[:, names.index("Hips")], positions[:, names.index("LeftFootMod")]
    assert (hips[:, 2] - foot[:, 2]).min() > 0.5  # z up, metres: the hips a leg above the foot
    assert 0.4 < np.median(hips[:, 2] - foot[:, 2]) / HEIGHT_M < 0.5  # a person's hips above the ankle
    travel = np.linalg.norm(hips[-1, :2] - hips[0, :2])
    assert 2.0 < travel < 8.0  # the walk's metres, horizontal
