"""mpr plugin: the LRFusionPR architecture and the importer of its released checkpoints."""
