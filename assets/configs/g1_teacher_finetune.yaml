# PPO fine-tuning of a behaviour-cloned G1 teacher (`dexray g1 teacher train --config THIS --init-bc RUN/bc.pt
# --demos DEMOS`): the paper's PPO settings (gamma 0.998, entropy 0.01, value coefficient 1, [512, 256, 128])
# with a KL-limited learning rate and a small initial noise, so that the updates stay near the clone's
# policy instead of exploring from scratch around it, and PPO batches of 512 steps per env (4096 on the
# 2 × 4 envs): with the default 64 (batches of 512) fine-tunes of the same clone went either way with the
# seed. assets/policies/g1_teacher_ppo.sh runs this for 200k env steps; the G1 study in the README (scaling
# over 1/2/4/8 workers, RSI against none) runs it for 100k with steps_per_iteration=64, as it was measured.
steps_per_iteration: 512
env:
  max_cycles: 6
worker_cpus: 0.25
total_env_steps: 100000
eval_episodes: 0
ppo:
  lr: 1.0e-05
  schedule: adaptive
  desired_kl: 0.003
  lr_bounds: [1.0e-07, 1.0e-04]
  init_std: 0.2
