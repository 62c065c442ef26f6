from agv_runtime.cli import main

raise SystemExit(main())
