"""A masked-PPO target planner (``ppo-target``): the ``dqn-target`` action space, encoding and path
follower, with the actor of a MaskablePPO policy choosing the target (docs/ppo.md)."""
