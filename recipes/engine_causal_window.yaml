# The paper's state machine on trailing (causal) windows, without the rules that look ahead: the windowed
# baseline the online engine (gfvla_data/online.py) is measured against (docs/engine.md, "Online").
window_mode: causal
confirm_eoo_by_release: false
refine_boundaries: false
