"""flowsim's command line (`flowsim`) and browser viewer (`flowsim-viewer`)."""
