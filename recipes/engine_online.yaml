# The online engine (gfvla_data/online.py), as gfvla_blocks computes observation.scene_graph while acting
# (lerobot_env_gfvla/scene_graph_obs.py): each frame's relations decided from the samples up to it, the windowed
# measures on trailing windows. Convert a training dataset with `--config recipes/engine_online.yaml` so that its
# scene graphs are the ones the env will show the policy. `lookahead_frames: N` lets a frame's relations be
# decided N frames later (more accurate onsets and stops; docs/engine.md, "Online").
window_mode: causal
online: true
lookahead_frames: 0
confirm_eoo_by_release: false
refine_boundaries: false
eoo_partner_stays: false
