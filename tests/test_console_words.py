"""Words an operator reads (issue 24, lists 7-9): a mistyped flag named with the right one and the
subcommand's usage, help that points to docs/, one "(the old gains stay in force)", a slider whose top the
stability check accepts, a 401 in the operator's words, the planner's clearance said as what it is,
a favicon and no warnings on start."""
import warnings

import pytest

from backend.cli import main
from server_fixtures import auth, client_for, control, make_state


def test_a_mistyped_flag_is_named_with_the_right_one_and_the_subcommands_usage(capsys, tmp_path):
    assert main(["mission", "import", str(tmp_path / "x.plan"), "--ouput", "y.yaml"]) == 2
    err = capsys.readouterr().err
    assert "unknown option --ouput: did you mean --out?" in err
    assert err.startswith("usage: qball mission import")            # the subcommand's usage, not qball's
    assert "required" not in err
    assert main(["sim", "scenario1", "--sed", "3"]) == 2
    err = capsys.readouterr().err
    assert "usage: qball sim" in err and "did you mean --seed?" in err
    # an abbreviation argparse accepts is not an error
    assert main(["mission", "import", str(tmp_path / "nope.plan"), "--ou", str(tmp_path / "y.yaml")]) == 2
    assert "no such file" in capsys.readouterr().err


def test_help_points_to_docs_not_the_shared_folder(capsys):
    with pytest.raises(SystemExit):
        main(["diagnose", "--help"])
    out = capsys.readouterr().out
    assert "docs/spec/diagnosis.md" in out and "shared/spec" not in out


@pytest.fixture
def app(tmp_path):
    state = make_state(tmp_path, start=False)
    return state, client_for(state)


def test_slider_tops_are_accepted_by_the_stability_check(app):
    state, c = app
    meta = c.get("/api/gains/meta").json()
    kp = next(f for f in meta["fields"] if f["path"] == "position.kp")
    top = kp["slider"][1]
    # the shipped kp is near the 5 deg phase-margin rule: the configured 2.5 top would be refused
    assert top < 2.5 and kp["slider_limited_by"] == "stability"
    h = control(c)
    assert c.patch("/api/params", json={"position": {"kp": top}}, headers=h).status_code == 200
    r = c.patch("/api/params", json={"position": {"kp": round(top * 1.1, 4)}}, headers=h)
    assert r.status_code == 422
    # said once, by the console's answer ("rejected, the old gains stay in force"), never per loop
    assert all("old gains stay in force" not in e["msg"] for e in r.json()["detail"])


def test_operator_words_for_a_missing_token_and_a_favicon(app):
    state, c = app
    r = c.post("/api/vehicle/land")
    assert r.status_code == 401 and "enter the token `qball serve` printed" in r.json()["detail"]
    f = c.get("/favicon.ico")
    assert f.status_code == 200 and f.headers["content-type"].startswith("image/svg+xml")


def test_the_planner_clearance_is_said_as_a_margin_beyond_the_safe_zone():
    from backend.commands.plan import _clearance_words
    w = _clearance_words(0.01, 0.31)
    assert "0.010 m to spare beyond the safe zone" in w and "closest approach" in w and "0.310 m" in w


def test_no_warnings_when_the_server_starts_and_serves(tmp_path):
    with warnings.catch_warnings(record=True) as seen:
        warnings.simplefilter("always")
        state = make_state(tmp_path, start=False)
        c = client_for(state)
        for path in ("/", "/api/config", "/api/console/config", "/api/gains/meta", "/openapi.json", "/api/events"):
            assert c.get(path).status_code == 200, path
    mine = [w for w in seen if "starlette" not in str(w.filename) and "testclient" not in str(w.filename)
            and "httpx" not in str(w.message)]
    assert not mine, [f"{w.category.__name__}: {w.message} ({w.filename})" for w in mine]
