"""``microcmm completion bash|zsh``: shell completion, generated from the parser itself (shtab),
so it can never disagree with the commands. Install: ``microcmm completion bash >
~/.local/share/bash-completion/completions/microcmm``; zsh: into a folder on ``$fpath`` as
``_microcmm``."""

from __future__ import annotations

SHELLS = ("bash", "zsh")


def register(sub) -> None:
    p = sub.add_parser("completion", help="print the shell completion script (bash or zsh)")
    p.add_argument("shell", choices=SHELLS)
    p.set_defaults(run=run, render=None)


def run(args) -> None:
    import shtab

    from . import build_parser

    print(shtab.complete(build_parser(), shell=args.shell), end="")
    return None
