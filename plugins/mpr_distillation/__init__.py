"""mpr plugin: the metric-learning and distillation losses of LRFusionPR."""
