"""Paper Fig. 5: entropy per sensor unit and heat capacity C = -beta dH/dbeta against beta.

Usage:  python scripts/fig5_sensor_entropy.py --agents runs/agents --out figures/
Agents are found as in analysis/figure_cli.py (ours under ``--agents``, the authors' when
their data is found). beta sweeps are cached in ``--cache`` (shared with Figs. 4, 8):
rerunning skips the sizes already swept. Defaults are the paper's protocol (101 betas in
[0.1, 10], 10^6 sweeps, reset every 5*10^4; slow); pass --sweeps 10000 for a quick look.
"""

from __future__ import annotations

from torch_ising.commands.figure_args import (
    add_beta_sweep_arguments,
    agent_sources,
    figure_parser,
    swept_curves,
)
from torch_ising.analysis.figures import fig_entropy_heat_capacity, save_figure


def main() -> None:
    parser = figure_parser(__doc__)
    add_beta_sweep_arguments(parser, sizes=[1, 2, 4, 8, 16, 32, 64])
    args = parser.parse_args()
    for source in agent_sources(args):
        data = swept_curves(source, args, "sensors")
        if not data:
            print(f"{source.who}: no agents found under {source.root}")
            continue
        fig = fig_entropy_heat_capacity(data, "sensors", None, source.title)
        print("wrote", *save_figure(fig, args.out, source.stem("fig5_sensor_entropy")))


if __name__ == "__main__":
    main()
