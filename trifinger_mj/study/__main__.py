from trifinger_mj.study import main

raise SystemExit(main())
