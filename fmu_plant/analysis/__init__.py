"""The closed-loop theory of the bicycle under the steering laws: the servo-constrained
systems (``systems``), the steer servo's record (``servo``), equilibria and stability
(``stability``, ``hopf``, ``sensitivity``), the sampled-data loop (``sampled_loop``), the
in-process reference (``monolithic``) and the critical speed of many parameter sets
(``uncertainty``)."""
