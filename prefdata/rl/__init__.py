"""Reinforcement learning in one home: the SAC agent, its replay buffer, the environment loop,
evaluation on the simulator and episode seeds, shared by ``prefdata train-policy`` (the zoo),
``pebble-finetune`` (``reward_learning.online``) and anything else that trains a policy.

- ``prefdata.rl.agent``: ``SACConfig``, ``SAC_PRESETS``, ``SACAgent`` (twin critics as one batched
  network, fused Adam, no host sync per update, no gradients nobody reads) and its ``Actor``.
- ``prefdata.rl.buffer``: ``ReplayBuffer`` and ``Batch``.
- ``prefdata.rl.loop``: ``OffPolicyLoop``, the one environment loop (random steps, one update per
  step after them, episode ends as the only place to checkpoint), and ``episode_seed``.
- ``prefdata.rl.evaluation``: ``evaluate``, deterministic evaluation episodes with fixed seeds.
- ``prefdata.rl.ops``: every private PyTorch kernel the models call (autograd's backward kernels,
  ``_foreach_*``, fused Adam, oneDNN's fused linear), probed once, a public equivalent where missing.
- ``prefdata.rl.reference``: ``ReferenceSAC`` and ``ReferenceIQL``, the updates written plainly with
  autograd and ``torch.optim.Adam``, that the fast agents are tested against.

Importing this package does not import torch; its modules do.
"""
