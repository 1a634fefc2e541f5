"""`mango envs`: every task, its factorizations and per-agent dims."""

import mango_manip

HELP = "list every task with its agent factorizations and observation/action dims"


def add_arguments(parser):
    parser.add_argument("--family", choices=["antmaze", "antsoccer", "pointmaze", "bimanual"],
                        help="only this family (bimanual: the two-Panda manipulation tasks)")


def _loco_rows(family_filter):
    import mango_loco
    from mango_loco import tasks

    rows = []
    seen = {}
    for name in mango_loco.LOCO_TASKS:
        fam = tasks.family(name)
        if family_filter and fam != family_filter:
            continue
        for conf in tasks.agent_confs(name):
            key = (fam, conf)
            if key not in seen:  # dims depend only on family and conf; build one env per pair
                env = mango_loco.make_env(name, conf)
                seen[key] = (
                    env.partition.num_agents,
                    env.observation_space(env.possible_agents[0]).shape[0],
                    env.action_space(env.possible_agents[0]).shape[0],
                    env.partition.global_obs_dim,
                )
                env.close()
            n, od, ad, gd = seen[key]
            rows.append((name, conf, n, str(od), ad, gd))
    return rows


def _bimanual_rows():
    from mango_manip.dataset_files import AGENT_CONF

    return [(name, AGENT_CONF, 2, "64x64x3", 8, mango_manip.task_dims(name)["state_dim"]) for name in mango_manip.TASKS]


def run(args):
    rows = []
    if args.family != "bimanual":
        rows += _loco_rows(args.family)
    if args.family in (None, "bimanual"):
        rows += _bimanual_rows()
    header = ("task", "agent_conf", "agents", "obs/agent", "act/agent", "global obs")
    widths = [max(len(str(r[i])) for r in rows + [header]) for i in range(len(header))]
    for r in [header] + rows:
        print("  ".join(str(v).ljust(w) for v, w in zip(r, widths)))
    return 0
