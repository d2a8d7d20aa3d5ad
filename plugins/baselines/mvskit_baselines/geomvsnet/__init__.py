"""GeoMVSNet-style components: dual FPN, geometry-aware aggregation with reference-feature
fusion, a regularizer with the previous probability volume as prior, the frequency-domain
depth filter, the PW + DDS loss and the official-checkpoint converter."""
