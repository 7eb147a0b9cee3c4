reupdate_after_gap: [true]
