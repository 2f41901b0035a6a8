"""Commands for swarms across machines: router, agent, security-init."""

from __future__ import annotations

import argparse

from commflock.bus.errors import CommflockError
from commflock.orchestrator.cli.security_args import report_security, security_options

__all__ = ["router_command", "agent_command", "security_init_command"]


def router_command(args: argparse.Namespace) -> int:
    """``commflock router``: a standalone zenoh router (a site) until SIGTERM or Ctrl-C."""
    import signal
    import threading

    import zenoh

    from commflock.bus.proc import raise_open_files
    from commflock.bus.scenario_checks import MAX_AGENTS
    from commflock.bus.security import merge_settings
    from commflock.bus.session import BusConfig, router_limits, split_endpoints, zenoh_config

    from commflock.orchestrator.runtime.security_options import router_setup

    listen, connect = split_endpoints(args.listen), split_endpoints(args.connect)
    setup = router_setup(security_options(args), listen, connect)
    # a site does not know how many agents will join it: as many as a run may have
    conf = BusConfig(mode="router", listen=listen, connect=connect,
                     extra=merge_settings(router_limits(MAX_AGENTS), setup.extra))
    raise_open_files()
    done = threading.Event()
    signal.signal(signal.SIGTERM, lambda *a: done.set())
    signal.signal(signal.SIGINT, lambda *a: done.set())
    try:
        session = zenoh.open(zenoh_config(conf))
    except zenoh.ZError as exc:
        if not setup.extra:
            raise
        raise CommflockError(f"the router did not start: {exc}; check the --tls-* files (PEM certificate and "
                             "its key) and that the --listen ports are free") from None
    with session:
        print(f"router listening on {', '.join(conf.listen)}" +
              (f", linked to {', '.join(conf.connect)}" if conf.connect else ""), flush=True)
        report_security(setup)
        # a timed wait: a SIGTERM that lands on one of zenoh's threads only sets Python's
        # pending flag, which an untimed wait in the main thread would never look at
        while not done.wait(0.5):
            pass
    return 0


def agent_command(args: argparse.Namespace) -> int:
    """``commflock agent``: one agent joining a run from another machine."""
    from commflock.agents.process import main as agent_main
    from commflock.bus.keys import validate_run_name
    from commflock.bus.session import BusConfig, split_endpoints
    from commflock.orchestrator.scenarios import resolve_scenario

    scenario = resolve_scenario(args.scenario).with_overrides(seed=args.seed, agents=args.agents)
    if not 0 <= args.id < scenario.agent_count:
        raise CommflockError(f"--id {args.id}: scenario {scenario.name!r} has agents 0..{scenario.agent_count - 1}")
    from commflock.orchestrator.runtime.security_options import client_setup

    connect = split_endpoints(args.connect)
    setup = client_setup(security_options(args), connect)
    report_security(setup)
    import zenoh

    try:
        agent_main(validate_run_name(args.run), args.id, scenario.to_dict(),
                   BusConfig(mode="client", connect=connect, extra=setup.extra))
    except zenoh.ZError as exc:
        if not setup.extra:
            raise
        raise CommflockError(f"agent {args.id} could not join {', '.join(connect)}: {exc}; check that --tls-ca is "
                             "the CA that signed the router's certificate and that the certificate names the host "
                             "in --connect, that the router demands no client certificate you did not give "
                             "(--tls-cert/--tls-key), and --user/--password-file") from None
    return 0


def security_init_command(args: argparse.Namespace) -> int:
    """``commflock security-init DIR``: a throwaway CA, certificates and passwords."""
    from commflock.orchestrator.runtime.security_options import parse_ids, parse_names, security_init

    agents = parse_ids(args.agents, "--agents")
    sites = parse_names(args.sites)
    written = security_init(args.dir, agents=agents, sites=sites, hosts=parse_names(args.hosts), days=args.days)
    print(f"wrote CA {written['ca']}, certificates for {', '.join(sites)} and agents {list(agents)}, passwords in "
          f"{written['passwords']}/ and the routers' dictionary {written['dictionary']}. Keep {args.dir}/ca.key off "
          "the robots; see docs/security.md for the commands.")
    return 0
