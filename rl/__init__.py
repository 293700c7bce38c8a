"""DQN and the paper's four learning schemes (C-RL, Co-MARL, PCo-MARL, D-MARL)."""
