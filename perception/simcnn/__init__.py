"""simcnn: a small CNN trained on simulator renders that answers the question tree from pixels (CPU)."""
