"""The run's memory figures: the RSS sum counts shared pages in every process, the total PSS once."""

import os

from commflock.orchestrator.runtime.memory import PssSampler, pss_total_mb, rss_sum_mb


def test_pss_of_a_process_is_below_its_rss_and_gone_pids_are_skipped():
    me = os.getpid()
    gone = 2**22 + 1  # above the kernel's largest pid
    rss, pss = rss_sum_mb([me, gone]), pss_total_mb([me, gone])
    assert pss is not None and 0 < pss < rss  # this interpreter shares its libraries' pages
    assert rss_sum_mb([me, me]) >= 2 * pss  # counted once per entry, as a sum over processes does
    assert pss_total_mb([gone]) is None


def test_sampler_takes_a_requested_sample_on_its_thread_with_the_agents_part():
    me = os.getpid()
    roles = {me: "agent"}
    sampler = PssSampler(lambda wanted: [p for p, r in roles.items() if wanted is None or r in wanted],
                         period_s=3600.0)
    with sampler:
        sampler.request()
        assert sampler.wait_samples(1, timeout_s=60.0)
    assert sampler.peak_mb is not None and sampler.agents_mb == sampler.peak_mb > 0
    roles[me] = "world"
    sampler.sample(agents=True)  # no agents: nothing to report for them
    assert sampler.agents_mb is None and sampler.samples == 2
