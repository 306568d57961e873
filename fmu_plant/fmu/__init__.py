"""The plant as FMI components: its stepping (``plant``), sensor noise (``noise``), variable
table (``variables``), the Python FMU (``bikefmu_bicycle_plant``, ``build``), the native FMU
(``native/``, ``native_table``, ``build_native``) and the Modelica export (``modelica``)."""
