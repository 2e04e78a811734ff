"""Output paths: where nothing can be written, figure formats, nothing half-written.

Every refused output is bad input: exit status 2, one line on stderr naming the
option or path, no traceback, and no file or folder left behind -- not even the
command's other, valid outputs.
"""

import errno
import os
from pathlib import Path

import matplotlib.pyplot as plt
import pytest

from tuner.cli import main
from tuner.errors import InputError
from tuner.io import FIGURE_FORMATS, atomic_path, check_output, figure_format, new_output_dir

ROOT = Path(__file__).resolve().parent.parent
# /proc takes no new files, even from root: a folder where nothing can be written
needs_proc = pytest.mark.skipif(not Path("/proc/self").is_dir(), reason="needs Linux /proc")
MAGIC = {"png": b"\x89PNG\r\n\x1a\n", "pdf": b"%PDF-"}


def run(capsys, *argv):
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


def _refused(capsys, folder, *argv, needle):
    """Run a command that must be refused; check the one line and that ``folder`` is unchanged."""
    before = sorted(folder.rglob("*"))
    code, out, err = run(capsys, *argv)
    assert code == 2, err
    assert err.count("\n") == 1 and err.startswith("tuner: error: ") and "Traceback" not in err
    assert needle in err, err
    assert sorted(folder.rglob("*")) == before  # nothing written, nothing left behind
    return err


@needs_proc
@pytest.mark.parametrize("flag,name", [("--csv", "x.csv"), ("--plot", "x.png")])
def test_simulate_into_an_unwritable_folder_is_bad_input(capsys, tmp_path, flag, name):
    err = _refused(capsys, tmp_path, "simulate", flag, f"/proc/{name}",
                   needle=f"{flag} /proc/{name}")
    assert "cannot write in folder '/proc'" in err
    assert not Path(f"/proc/{name}").exists()


@needs_proc
def test_valid_csv_is_not_written_when_the_plot_cannot_be(capsys, tmp_path):
    _refused(capsys, tmp_path, "simulate", "--csv", tmp_path / "ok.csv", "--plot", "/proc/x.png",
             needle="--plot /proc/x.png")


@pytest.mark.parametrize("name,shown", [("out.txt", "'.txt'"), ("out.jpg", "'.jpg'"),
                                        ("out", "(no extension)"), ("out.png.bak", "'.bak'")])
def test_unknown_figure_extension_is_refused(capsys, tmp_path, name, shown):
    err = _refused(capsys, tmp_path, "simulate", "--csv", tmp_path / "ok.csv",
                   "--plot", tmp_path / name, needle=f"--plot {tmp_path / name}")
    assert f"unknown figure format {shown}" in err and ".png, .svg or .pdf" in err


@pytest.mark.parametrize("name", ["f.png", "f.svg", "f.pdf", "F.PDF"])
def test_figure_is_written_in_the_format_its_extension_names(capsys, tmp_path, name):
    path = tmp_path / name
    code, _, err = run(capsys, "simulate", "--plot", path, "--json")
    assert code == 0 and err == ""
    data = path.read_bytes()
    fmt = Path(name).suffix[1:].lower()
    if fmt == "svg":
        assert b"<svg" in data[:2000] and data.rstrip().endswith(b"</svg>")
    else:
        assert data.startswith(MAGIC[fmt])
    assert [p.name for p in tmp_path.iterdir()] == [name]  # no temporary file left


def test_figure_formats_are_the_ones_matplotlib_writes():
    supported = plt.figure().canvas.get_supported_filetypes()
    plt.close("all")
    assert set(FIGURE_FORMATS) <= set(supported)


def test_plot_over_csv_is_refused(capsys, tmp_path):
    same = tmp_path / "x.png"
    _refused(capsys, tmp_path, "simulate", "--csv", same, "--plot", same, "--force",
             needle="the same file as --csv")


def test_plot_onto_a_folder_is_refused(capsys, tmp_path):
    (tmp_path / "d.png").mkdir()
    _refused(capsys, tmp_path, "simulate", "--plot", tmp_path / "d.png", "--force",
             needle="is a directory")


def test_plot_in_a_missing_folder_is_refused(capsys, tmp_path):
    _refused(capsys, tmp_path, "simulate", "--plot", tmp_path / "no" / "x.svg",
             needle="does not exist")


@pytest.mark.skipif(os.name != "posix" or os.geteuid() == 0,
                    reason="root writes into read-only folders")
def test_read_only_folder_is_bad_input(capsys, tmp_path):
    folder = tmp_path / "ro"
    folder.mkdir()
    folder.chmod(0o555)
    try:
        _refused(capsys, tmp_path, "simulate", "--csv", folder / "x.csv",
                 needle="cannot write in folder")
    finally:
        folder.chmod(0o755)


def test_library_figure_paths_follow_the_same_rule(tmp_path):
    from tuner import simulate
    from tuner.plots import plot_response

    res = simulate(10.8, 17.7, 3.2)
    with pytest.raises(InputError, match=r"x\.txt: unknown figure format '\.txt'"):
        plot_response(res, tmp_path / "x.txt")
    assert plt.get_fignums() == [] and list(tmp_path.iterdir()) == []  # figure closed
    plot_response(res, tmp_path / "x.pdf")
    assert (tmp_path / "x.pdf").read_bytes().startswith(MAGIC["pdf"])


def _tuning_config(tmp_path):
    cfg = tmp_path / "cfg" / "c.yaml"
    cfg.parent.mkdir()
    cfg.write_text("name: c\nengines: [{name: classical}]\noutput: {plots: false}\n")
    return cfg


def _map_config(tmp_path):
    cfg = tmp_path / "cfg" / "m.yaml"
    cfg.parent.mkdir()
    cfg.write_text("name: m\nmaps:\n  - {name: a, x: {axis: kp, range: [0, 30], points: 4}, "
                   "y: {axis: kd, range: [0, 6], points: 4}, fixed: {ki: 17.7}, metrics: false}\n")
    return cfg


@needs_proc
@pytest.mark.parametrize("command", ["run", "map"])
@pytest.mark.parametrize("out,extra,needle", [
    ("/proc/x", (), "/proc/x: cannot create output folder"),
    ("/proc", ("--force",), "/proc: cannot write in output folder"),
])
def test_out_where_nothing_can_be_written_is_bad_input(capsys, tmp_path, command, out, extra,
                                                       needle):
    cfg = (_tuning_config if command == "run" else _map_config)(tmp_path)
    _refused(capsys, tmp_path, command, cfg, "--out", out, *extra, "--quiet", needle=needle)


def test_output_folders_made_for_an_unwritable_out_are_removed(tmp_path, monkeypatch):
    def refuse(*args, **kwargs):
        raise OSError(errno.EROFS, os.strerror(errno.EROFS))

    monkeypatch.setattr("tuner.io.tempfile.mkstemp", refuse)
    with pytest.raises(InputError, match="cannot write in output folder"):
        new_output_dir(tmp_path / "a" / "b")
    assert list(tmp_path.iterdir()) == []


def test_disk_refusing_the_write_is_bad_input_and_leaves_nothing(tmp_path):
    target = tmp_path / "x.csv"
    with pytest.raises(InputError, match=r"--csv .*x\.csv: cannot write \(No space left"):
        with atomic_path(target, option="--csv"):
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("error", [
    OSError(errno.EBADF, os.strerror(errno.EBADF)),
    # another file missing while the figure is drawn (a font, say) is no fault of the output path
    FileNotFoundError(errno.ENOENT, os.strerror(errno.ENOENT), "/usr/share/fonts/x.ttf"),
])
def test_other_os_errors_in_the_write_stay_internal(tmp_path, error):
    with pytest.raises(OSError) as info:
        with atomic_path(tmp_path / "x.csv"):
            raise error
    assert info.value is error and list(tmp_path.iterdir()) == []


def test_check_output_leaves_no_trial_file(tmp_path):
    assert check_output(tmp_path / "x.csv", option="--csv") == tmp_path / "x.csv"
    assert list(tmp_path.iterdir()) == []


def test_figure_format_examples():
    assert [figure_format(f"a.{f}") for f in FIGURE_FORMATS] == list(FIGURE_FORMATS)
    with pytest.raises(InputError, match=r"^--plot a\.gif: unknown figure format"):
        figure_format("a.gif", option="--plot")


@pytest.mark.parametrize("name", [".", ".."])
def test_map_names_that_leave_the_output_folder_are_refused(capsys, tmp_path, name):
    cfg = _map_config(tmp_path)
    cfg.write_text(cfg.read_text().replace("name: a,", f"name: '{name}',"))
    _refused(capsys, tmp_path, "map", cfg, "--out", tmp_path / "out", "--quiet",
             needle="maps[0].name")
