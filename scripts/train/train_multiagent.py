"""Multi-agent training on TherapyParallelEnv with SuperSuit and SB3: one shared PPO policy plays
every agent; with --tumour it also plays the adaptive tumour (self-play).

Entry point: the code is tissue_env/studies/train_multiagent.py; ``--help`` lists the options.
"""
from tissue_env.studies.train_multiagent import main

if __name__ == "__main__":
    main()
