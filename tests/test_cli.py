"""The snn-cl command line: info reports a real recording, refuses a bad file, delegates flags."""

from snn_cl.cli import main


def test_info_reports_the_real_recording(davis346_path, capsys):
    assert main(["info", str(davis346_path)]) == 0
    out = capsys.readouterr().out
    assert "346x260" in out
    assert "78,830 (41,257 ON)" in out
    assert "59 of 260x346" in out


def test_info_refuses_a_bad_file_with_its_name(tmp_path, capsys):
    bad = tmp_path / "broken.npz"
    bad.write_bytes(b"not a zip file")
    assert main(["info", str(bad)]) == 1
    err = capsys.readouterr().err
    assert "broken.npz" in err


def test_delegated_subcommand_takes_its_own_flags(assets_dir, monkeypatch, capsys):
    monkeypatch.setenv("SNN_CL_ASSETS", str(assets_dir))
    assert main(["fetch-assets", "--check", "vtest.avi"]) == 0
    assert "vtest.avi" in capsys.readouterr().out
