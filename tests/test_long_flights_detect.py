"""Longer flights must never detect less (issue 26 item 9).

With a fixed count of ten cross-validation blocks, a 60 s hover's blocks were 6 s long: its climb, the only
stretch where the height and the speed change, fell in one block and so in one fold.  That fold's fit,
trained without the climb, left the height scale (or the drag) free, and the spread over the folds called
the parameter unidentifiable: at their proof size the campaign named the mocap height scale in about 25 %
of 60 s hovers and body drag in about 60 %, against all 15 and 30 s ones.  Now a flight gets as many
blocks as keep each at most `selection.max_block_s` (3 s) long.
"""
import pytest

from sim.diagnosis.selection import n_blocks
from sim.diagnosis.settings import load_settings


def test_block_count_follows_the_flights_length():
    sel = load_settings().selection
    assert (sel.blocks, sel.max_block_s) == (10, 3.0)
    # 15 s and 30 s flights keep their ten blocks (1.5 s and 3 s long); 60 s gets 20 of 3 s, 61 s 21
    assert [n_blocks(sel, s) for s in (15.0, 30.0, 60.0, 61.0, 0.0)] == [10, 10, 20, 21, 10]
    assert n_blocks(sel.model_copy(update={"max_block_s": 0.0}), 600.0) == 10


@pytest.mark.slow
@pytest.mark.parametrize("effect", ["mocap_height_scale", "body_drag"])
def test_a_sixty_second_hover_names_what_a_fifteen_second_one_does(effect):
    from backend.campaign.flights import flight_spec, nominal_config
    from sim.diagnosis import diagnose
    from sim.flightspec import fly_specs
    for duration in (15, 60):
        spec = flight_spec({"group": effect, "vehicle": "", "mission": "hover", "duration_s": duration,
                            f"effect_size.{effect}": 1.0, "seed": 1}, record=True)
        rec = fly_specs([spec])[0]["recording"].without_truth()
        res = diagnose(rec, nominal_config(""))
        assert effect in [f["effect"] for f in res["findings"]], (duration, res["selection"]["steps"][0])
        blocks = res["cross_validation"]["blocks"]
        assert blocks == 10 if duration == 15 else blocks >= 18      # a 60 s hover compares about 57 s
