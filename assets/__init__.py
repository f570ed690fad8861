"""flowsim's data files, installed as the package `flowsim_assets`: scenes (TOML) and meshes."""
