//! GaussianGrasper and its baselines: reconstruction, EFD, open-vocabulary query.
