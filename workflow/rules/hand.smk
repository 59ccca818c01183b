# hand stage rules (see workflow/rules/common.smk for SHEET, OBJECTS, capture_dir, ...).
