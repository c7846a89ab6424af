mode: single_scan
