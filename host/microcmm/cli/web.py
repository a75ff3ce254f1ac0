"""``microcmm web``: the operator's browser UI, a client of the daemons on zenoh."""

from __future__ import annotations

import json
import sys

from .args import DEFAULT_ENDPOINT, LOOPBACK, add_machine, add_zenoh, address, folder, machine


def register(sub) -> None:
    p = sub.add_parser("web", help="the operator's web UI for every machine on the network (open it in a browser)")
    add_zenoh(p)
    p.add_argument("--bind", type=address, default=("127.0.0.1", 8080), metavar="HOST:PORT",
                   help="where to listen (default 127.0.0.1:8080; any other address needs --token-file)")
    p.add_argument("--token-file", metavar="FILE",
                   help='TOML with operator = "…" and watcher = "…": who may command and who may watch')
    p.add_argument("--out", type=folder, default="out/web", help="where program reports go (default %(default)s)")
    add_machine(p)
    p.set_defaults(run=run_web, render=None)


def run_web(args) -> None:
    from ..daemon import zenoh_config
    from ..daemon.session import zenoh_reason
    from ..errors import MicroCMMError
    from ..web import serve
    from ..web.tokens import Tokens
    from .daemon import _stop_on_signals

    host, port = args.bind
    tokens = Tokens.load(args.token_file) if args.token_file else Tokens(None)
    if host not in LOOPBACK and not tokens.required:
        raise MicroCMMError(f"--bind {host}:{port} opens the UI to that network: give --token-file "
                            "(operator and watcher tokens; see the README's web UI section)")
    if host not in LOOPBACK:
        print(f"warning: the web UI on {host}:{port} is open to that network, over plain HTTP: the tokens "
              "cross it in the clear unless a TLS proxy stands in front", file=sys.stderr)
    cfg = zenoh_config(connect=args.connect or (None if args.zenoh_config else [DEFAULT_ENDPOINT]),
                       config_file=args.zenoh_config)

    def ready(addr):
        url = f"http://{addr[0]}:{addr[1]}/"
        print(json.dumps({"web": url, "tokens": tokens.required}), flush=True)
        print(f"microcmm web on {url}" + (" (open it with ?token=YOUR_TOKEN)" if tokens.required else ""),
              file=sys.stderr, flush=True)

    serve(machine(args), cfg, host, port, tokens, args.out, _stop_on_signals(), ready,
          lambda exc: print(f"microcmm web: waiting for zenoh: {zenoh_reason(exc)}", file=sys.stderr, flush=True))
