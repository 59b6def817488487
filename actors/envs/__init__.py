"""Gymnasium envs hosted by rollout workers; importing this package registers them (idempotently)."""

from dexray.actors.envs.pendubot import register_envs as _register_pendubot

_register_pendubot()
