"""Agents: networks, replay buffer, exploration noise, DDPG and TD3."""
