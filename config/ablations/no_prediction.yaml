# The paper's "w/o Prediction" ablation (Table II): the tree sees the perception's own track
# states, not predicted forward by the latency. Nothing else changes.
#   aprebot eval --suite paper --trials 50 --config config/ablations/no_prediction.yaml
prediction:
  enabled: false
