"""Shared building blocks of the methods (SPEC §4): Fourier features, MLP with mid skip,
LSA-Conv / LSA-small conv, D/U resampling, the LSA-Conv mesh encoder and the conv decoder skeleton."""
