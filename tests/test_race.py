"""The race of add()'s starts (fits.diagnosis.race): who stops, and that a refit obeys it."""
import numpy as np

from fits.diagnosis import race as R


def _run(entrant, costs, start=1):
    for k, c in enumerate(costs, start):
        entrant.at(k, c)
        if entrant.should_stop():
            return k
    return None


def test_a_crawling_start_far_behind_the_leader_stops_after_its_window():
    race = R.Race()
    leader, slow = race.entrant(150), race.entrant(150)
    leader.at(30, 1.0)
    # falls 0.1 % per iteration: 150 iterations at twice that pace reach only e^-0.3
    assert _run(slow, [50.0 * 0.999 ** k for k in range(40)]) == R.WINDOW + 1
    assert not leader.should_stop()


def test_no_start_stops_before_its_window_and_a_close_one_only_when_it_cannot_win_much():
    race = R.Race()
    leader, early = race.entrant(150), race.entrant(150)
    leader.at(5, 1.0)
    assert _run(early, [1e6] * R.WINDOW) is None             # no pace known yet
    # flat just behind: it could not end more than CLOSE below the leader
    assert _run(race.entrant(150), [1.0 + 0.5 * R.CLOSE] * 40) == R.WINDOW + 1
    # 20 % behind, but still falling 0.5 % an iteration: within twice its iterations it could
    assert _run(race.entrant(150), [1.2 * 0.995 ** k for k in range(40)]) is None


def test_a_start_falling_fast_enough_to_catch_up_goes_on():
    race = R.Race()
    race.entrant(150).at(1, 1.0)
    steep = race.entrant(150)
    # falls 30 % per iteration from 1000x the leader: twice its pace over twice the
    # iterations it has run reaches it
    assert _run(steep, [1000.0 * 0.7 ** k for k in range(40)]) is None
    # the same pace with little budget left cannot
    late = race.entrant(15)
    assert _run(late, [1000.0 * 0.7 ** k for k in range(14)]) is not None


def test_a_start_is_judged_over_twice_the_iterations_it_has_run_not_its_whole_budget():
    race = R.Race()
    race.entrant(150).at(1, 1.0)
    # 5 % per iteration from 1000x: 139 iterations left at twice that pace would reach the
    # leader, but not the 2 x 11 its horizon allows
    assert _run(race.entrant(150), [1000.0 * 0.95 ** k for k in range(60)]) == R.WINDOW + 1


def test_the_leader_is_the_best_of_the_others_and_a_start_never_races_itself():
    race = R.Race()
    alone = race.entrant(150)
    assert _run(alone, [100.0 * 0.9999 ** k for k in range(40)]) is None
    other = race.entrant(150)
    other.at(1, 1000.0)                       # behind: the first start still goes on
    assert _run(alone, [99.0] * 20, start=41) is None
    other.at(2, 1.0)                          # now far ahead: the crawling first start stops
    assert _run(alone, [99.0] * 5, start=61) == 61


def test_a_refit_stops_when_its_entrant_cannot_catch_the_leader():
    from fits.diagnosis.data import DiagnosisData
    from fits.diagnosis.refit import refit
    from fits.model.damper import DamperModel
    from fits.spencer.parameters import sim_rig_damper
    from tests.test_diagnosis import session_table

    data = DiagnosisData.from_samples(session_table({"coulomb_friction": {"force_N": 60.0}},
                                                    seconds=1.5, freqs=(2.0,), currents=(0.0,)))
    model = DamperModel(sim_rig_damper())
    free_iterations = []
    free = refit(data, model, effects_to_fit=["coulomb_friction"], max_iter=40,
                 on_iter=free_iterations.append)
    assert len(free_iterations) > R.WINDOW + 1          # unraced, it goes on
    heard = []
    race = R.Race()
    race.entrant(40).at(1, 1e-30 * free.rss_train)          # a leader no one can catch
    entrant = race.entrant(40)

    def on_cost(k, cost):
        heard.append((k, cost))
        entrant.at(k, cost)
    raced = refit(data, model, effects_to_fit=["coulomb_friction"], max_iter=40,
                  on_cost=on_cost, should_stop=entrant.should_stop)
    ks, costs = zip(*heard)
    assert list(ks) == list(range(1, len(ks) + 1)) and list(costs) == sorted(costs, reverse=True)
    assert entrant.stopped_at == R.WINDOW + 1 and len(ks) == R.WINDOW + 1
    assert raced.rss_train == costs[-1] >= free.rss_train
    assert np.isfinite(raced.force_N).all()


def test_a_refit_that_has_stopped_paying_stops_and_one_still_falling_goes_on():
    """`SlowFall` (the base refit's stop): less than `fraction` over `window` iterations."""
    creeping = R.SlowFall(6, 1e-3)
    # 0.01 % an iteration: 0.06 % over six, under the 0.1 %
    assert _run(creeping, [2.5e8 * 0.9999 ** k for k in range(40)]) == 7
    falling = R.SlowFall(6, 1e-3)
    assert _run(falling, [2.5e8 * 0.999 ** k for k in range(40)]) is None      # 0.6 % over six
    # a plateau that a fresh Jacobian ends within the window is no stall
    jumpy = R.SlowFall(6, 1e-3)
    assert _run(jumpy, [1.0] * 4 + [0.9] * 4 + [0.8] * 4) is None


def test_a_posted_cost_leads_and_without_a_margin_any_win_keeps_a_start_going():
    """The ranking's cold check (`rank_effects`) posts the warm refits' costs and races the cold
    ones with no margin: a cold refit that could still beat them at all goes on, one that
    cannot stops."""
    strict, usual = R.Race(close=0.0), R.Race()
    for race in (strict, usual):
        race.post(1.0)
    # 3 % behind, falling 0.1 % an iteration: within twice its iterations it gains 4.4 %
    nearly = [1.03 * 0.999 ** k for k in range(40)]
    assert _run(strict.entrant(60), nearly) is None
    assert _run(usual.entrant(60), nearly) == R.WINDOW + 1          # not 5 % below: stops
    # far behind and crawling: stopped either way
    assert _run(strict.entrant(60), [30.0 * 0.999 ** k for k in range(40)]) == R.WINDOW + 1
