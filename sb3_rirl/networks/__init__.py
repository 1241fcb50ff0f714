"""The torch modules: the discriminators, the policies and the fast recurrent path they share.

- :mod:`~sb3_rirl.networks.discriminator`: ``D(a_t, O_t)``, recurrent (the paper's) or memoryless;
- :mod:`~sb3_rirl.networks.policies`: sb3-contrib's LSTM policies on the fast sequence path;
- :mod:`~sb3_rirl.networks.recurrent`: that path (one cuDNN/packed LSTM call per sequence batch).
"""
