"""One word, one thing: `--vehicle` is a vehicle file in every command (what `qball serve` flies is
`--vehicle-kind`), and the sources cite the living specs (docs/spec/), not the original copies."""
from pathlib import Path

import pytest

from backend.cli import build_parser, main
from backend.commands.station import vehicle_kind

REPO = Path(__file__).resolve().parents[1]
CF = REPO / "configs" / "vehicle" / "crazyflie21.yaml"


@pytest.mark.parametrize("command", [["sim", "hover", "--out", "x"], ["serve"], ["plan", "idvd_obstacle"],
                                     ["emulate", "--listen", "tcpip://127.0.0.1:0"], ["calibrate", "f.csv", "--out", "v.yaml"],
                                     ["diagnose", "f.csv"]])
def test_vehicle_is_a_vehicle_file_everywhere(command):
    args = build_parser().parse_args([*command, "--vehicle", str(CF)])
    assert Path(getattr(args, "vehicle_file", None) or args.vehicle) == CF


def test_serve_vehicle_kind_and_the_old_spellings(capsys):
    p = build_parser()
    assert vehicle_kind(p.parse_args(["serve"])) == "sim"
    assert vehicle_kind(p.parse_args(["serve", "--vehicle-kind", "qball"])) == "qball"
    old = p.parse_args(["serve", "--vehicle", "qball"])          # the meaning before: still works, and says so
    assert vehicle_kind(old) == "qball" and old.vehicle_file is None
    assert "--vehicle qball is deprecated: say --vehicle-kind qball" in capsys.readouterr().err
    assert p.parse_args(["serve", "--vehicle-file", str(CF)]).vehicle_file == CF      # the old file option
    both = p.parse_args(["serve", "--vehicle", "sim", "--vehicle-kind", "qball"])
    with pytest.raises(Exception, match="disagree"):
        vehicle_kind(both)


def test_serve_help_names_the_kind_option(capsys):
    with pytest.raises(SystemExit):
        main(["serve", "--help"])
    out = capsys.readouterr().out
    assert "--vehicle-kind {sim,qball}" in out and "--vehicle FILE" in out and "--vehicle-file" not in out


def test_a_real_vehicle_without_a_link_is_one_clear_error(capsys):
    assert main(["serve", "--vehicle-kind", "qball", "--no-view"]) == 2
    assert "--vehicle-kind qball needs --link" in capsys.readouterr().err


def test_sources_cite_the_living_specs():
    """docs/spec/*.md is the living version; /work/shared/spec is the original the project started from."""
    cited = []
    for top in ("backend", "sim", "bench", "configs", "frontend"):
        for f in (REPO / top).rglob("*"):
            if f.is_file() and f.suffix in {".py", ".yaml", ".js", ".html", ".md"} and "shared/spec" in f.read_text():
                cited.append(str(f.relative_to(REPO)))
    assert not cited, cited
