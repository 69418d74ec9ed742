from epc_hil.cli import main

raise SystemExit(main())
